"""The prepared GPU scripts (never run in CI: no GPU) call modules and files that exist, and parse."""

import importlib.util
import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPTS = ["experiments/device_check.sh", "experiments/bench/gpu.sh"]


def _runnable(module: str) -> bool:
    """``python -m module`` would start: a module, or a package with a ``__main__``."""
    spec = importlib.util.find_spec(module)
    if spec is None:
        return False
    return spec.submodule_search_locations is None or importlib.util.find_spec(module + ".__main__") is not None


@pytest.mark.parametrize("script", SCRIPTS)
def test_device_script_calls_what_exists(script):
    text = (ROOT / script).read_text()
    subprocess.run(["bash", "-n", str(ROOT / script)], check=True)  # syntax only
    modules = re.findall(r"python3? -m ([\w.]+)", text)
    files = re.findall(r"python3? ([\w/]+\.py)", text)
    assert modules or files, script
    for m in modules:
        assert _runnable(m), f"{script}: python -m {m} cannot start"
    for f in files:
        assert (ROOT / f).is_file(), f"{script}: {f} does not exist"
    assert not _runnable("jaxforce.no_such_module")
