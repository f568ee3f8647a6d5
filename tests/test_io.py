import json
import os

import numpy as np
import pytest

import jaxforce as jf
from jaxforce.io import atomic_savez, atomic_write_text, load_params, manifest, read_mapping, save_params


def test_params_round_trip_json_and_toml(tmp_path):
    for name in ("proposed", "pid_dob", "mfitsmc"):
        c = jf.controller(name)
        p = c.default_params()
        save_params(tmp_path / f"{name}.json", name, p)
        got_name, q = load_params(tmp_path / f"{name}.json", expect=name)
        assert got_name == c.name
        for a, b in zip(jax_leaves(p), jax_leaves(q)):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    (tmp_path / "p.toml").write_text('controller = "proposed"\n[params.gains]\nmu = 7.0\n')
    _, q = load_params(tmp_path / "p.toml")
    assert float(q.gains.mu) == 7.0 and float(q.gains.beta) == 1000.0


def jax_leaves(t):
    import jax

    return jax.tree_util.tree_leaves(t)


def test_wrong_controller_and_bad_values(tmp_path):
    save_params(tmp_path / "p.json", "proposed", jf.controller("proposed").default_params())
    with pytest.raises(jf.ParameterError, match="not 'pid_dob'"):
        load_params(tmp_path / "p.json", expect="pid_dob")
    (tmp_path / "bad.json").write_text(json.dumps({"controller": "proposed", "params": {"gains": {"alpha": -1}}}))
    with pytest.raises(jf.ParameterError, match="FeedbackGains.alpha"):
        load_params(tmp_path / "bad.json")
    (tmp_path / "nokeys.json").write_text("{}")
    with pytest.raises(jf.ParameterError, match="'controller' and 'params'"):
        load_params(tmp_path / "nokeys.json")


def test_read_mapping_errors(tmp_path):
    with pytest.raises(jf.ParameterError, match="cannot be read"):
        read_mapping(tmp_path / "missing.toml", "config")
    (tmp_path / "x.toml").write_text("a = [")
    with pytest.raises(jf.ParameterError, match="not valid TOML"):
        read_mapping(tmp_path / "x.toml", "config")
    (tmp_path / "y.json").write_text("[1, 2]")
    with pytest.raises(jf.ParameterError, match="mapping"):
        read_mapping(tmp_path / "y.json", "config")


def test_atomic_writes_leave_no_temp_files(tmp_path):
    atomic_write_text(tmp_path / "a.txt", "hello")
    atomic_savez(tmp_path / "b.npz", x=np.arange(3))
    assert (tmp_path / "a.txt").read_text() == "hello"
    assert np.load(tmp_path / "b.npz")["x"].tolist() == [0, 1, 2]

    def boom(_f):
        raise RuntimeError("interrupted")

    from jaxforce.io import atomic_write

    with pytest.raises(RuntimeError):
        atomic_write(tmp_path / "a.txt", boom)
    assert (tmp_path / "a.txt").read_text() == "hello"  # the old file survives
    assert sorted(os.listdir(tmp_path)) == ["a.txt", "b.npz"]


def test_manifest_has_config_seed_versions():
    m = manifest({"k": 1}, seed=5)
    assert m["config"] == {"k": 1} and m["seed"] == 5
    assert {"jax", "jaxlib", "numpy", "jaxforce", "devices"} <= set(m["versions"])


def test_params_spec_name_prefix(tmp_path):
    from jaxforce.io import load_params_spec, split_params_spec
    from jaxforce.sweep.config import params_files_from_paths

    assert split_params_spec("proposed=a/b.json") == ("proposed", "a/b.json")
    assert split_params_spec("a/b.json") == (None, "a/b.json")
    assert split_params_spec("./x=y.json") == (None, "./x=y.json")
    path = tmp_path / "p.json"
    save_params(path, "pid_dob", jf.controller("pid_dob").default_params())
    name, p, got_path = load_params_spec(f"pid_dob={path}")
    assert name == "pid_dob" and got_path == str(path) and float(p.kp) == 50.0
    # the sweep accepts the same forms as `jaxforce experiment --params`
    assert params_files_from_paths([str(path), f"pid_dob={path}"]) == (("pid_dob", str(path)),) * 2
    with pytest.raises(jf.ParameterError, match="not 'proposed'"):
        params_files_from_paths([f"proposed={path}"])


def test_files_follow_the_umask(tmp_path):
    import stat

    old = os.umask(0o027)
    try:
        atomic_write_text(tmp_path / "a.json", "{}")
        atomic_savez(tmp_path / "b.npz", x=np.arange(2))
    finally:
        os.umask(old)
    for name in ("a.json", "b.npz"):
        assert stat.S_IMODE((tmp_path / name).stat().st_mode) == 0o640


def test_params_file_schema_2_and_schema_1(tmp_path):
    from jaxforce.io import SCHEMA_VERSION, read_params_file

    save_params(tmp_path / "p.json", "proposed", jf.controller("proposed").default_params(), Ts=2e-3, tuned_by="x")
    doc = json.loads((tmp_path / "p.json").read_text())
    assert doc["schema_version"] == SCHEMA_VERSION and doc["jaxforce_version"] == jf.__version__
    assert doc["controller"] == "proposed" and doc["Ts"] == 2e-3 and doc["tuned_by"] == "x"
    assert doc["units"]["gains.alpha"] == "s" and doc["units"]["rbf.centres"] == "-"
    f = read_params_file(tmp_path / "p.json")
    assert f.Ts == 2e-3 and f.schema_version == 2 and f.extra == {"tuned_by": "x"}
    (tmp_path / "old.json").write_text(json.dumps({"controller": "proposed", "params": {"gains": {"mu": 3.0}}}))
    f = read_params_file(tmp_path / "old.json")
    assert f.schema_version == 1 and f.Ts is None and float(f.params.gains.mu) == 3.0
    doc["units"]["gains.alpha"] = "ms"
    (tmp_path / "ms.json").write_text(json.dumps(doc))
    with pytest.raises(jf.ParameterError, match="units.gains.alpha = 'ms'"):
        read_params_file(tmp_path / "ms.json")
    (tmp_path / "new.json").write_text(json.dumps({**doc, "schema_version": 99}))
    with pytest.raises(jf.ParameterError, match="schema_version = 99"):
        read_params_file(tmp_path / "new.json")


@pytest.mark.parametrize("params,match", [
    ({"gains": {"mu": "ten"}}, r"gains.mu = 'ten' is not a number"),
    ({"gains": {"mu": True}}, r"gains.mu = True is not a number"),
    ({"gains": {"mu": [1.0]}}, r"gains.mu = \[1.0\] is not a number"),
    ({"gains": 3}, r"gains: expected a table"),
    ({"rbf": {"scale": [1.0, 2.0]}}, r"rbf.scale has shape \(2,\); expected \(3,\)"),
    ({"rbf": {"widths": [1.0] * 26}}, r"widths"),
    ({"rbf": {"centres": [1.0, 2.0, 3.0]}}, r"rbf.centres has shape \(3,\); expected a 2-dimensional"),
    ({"rbf": {"scale": [1.0, [2.0], 3.0]}}, r"rbf.scale"),
])
def test_bad_values_in_params_files(tmp_path, params, match):
    (tmp_path / "p.json").write_text(json.dumps({"controller": "proposed", "params": params}))
    with pytest.raises(jf.ParameterError, match=match):
        load_params(tmp_path / "p.json")


def test_units_registry_covers_every_leaf_and_agrees_with_the_field_comments():
    import dataclasses
    import inspect
    import re

    from jaxforce.units import PARAMS, check_shapes, leaves

    def comments(cls, prefix=""):
        src = inspect.getsource(cls)
        out = {}
        for f in dataclasses.fields(cls):
            m = re.search(rf"^\s+{f.name}: [^#\n]*#\s*(.+)$", src, re.M)
            if m:
                out[prefix + f.name] = m.group(1).strip()
            default = getattr(cls(), f.name)
            if dataclasses.is_dataclass(default):
                out.update(comments(type(default), f"{prefix}{f.name}."))
        return out

    trees = [jf.controller(n).default_params() for n in ("proposed", "pid_dob", "mfitsmc")] + [jf.world()]
    for tree in trees:
        reg = PARAMS[type(tree).__name__]
        assert set(leaves(tree)) <= set(reg), type(tree).__name__
        check_shapes(tree)
        for path, unit in comments(type(tree)).items():
            if path in reg:
                assert reg[path].unit == unit, (path, reg[path].unit, unit)


def test_manifest_names_commit_argv_flags():
    m = manifest({}, argv=["jaxforce", "simulate"])
    assert m["argv"] == ["jaxforce", "simulate"] and isinstance(m["xla_flags"], str)
    assert m["git"] is None or len(m["git"]["commit"]) == 40


def test_a_file_with_the_old_mislabelled_K2_unit_still_reads(tmp_path):
    """MFITSMC's K2 was labelled (N s)^(1-gamma_s)/s though its values were always in N^(1-gamma_s)/s."""
    from jaxforce.io import read_params_file

    save_params(tmp_path / "m.json", "mfitsmc", jf.controller("mfitsmc").default_params())
    doc = json.loads((tmp_path / "m.json").read_text())
    assert doc["units"]["K2"] == "N^(1-gamma_s)/s"
    doc["units"]["K2"] = "(N s)^(1-gamma_s)/s"
    (tmp_path / "old.json").write_text(json.dumps(doc))
    assert float(read_params_file(tmp_path / "old.json").params.K2) == 0.1
    doc["units"]["K2"] = "N/s"
    (tmp_path / "bad.json").write_text(json.dumps(doc))
    with pytest.raises(jf.ParameterError, match="units.K2 = 'N/s'"):
        read_params_file(tmp_path / "bad.json")


def test_the_command_line_as_typed(monkeypatch):
    """Manifests recorded the entry point's full path (/.../bin/jaxforce) or a module file for python -m."""
    import sys

    from jaxforce.io import command_line

    monkeypatch.setattr(sys, "argv", ["/venv/bin/jaxforce", "sweep", "--lhs", "8"])
    monkeypatch.setattr(sys, "orig_argv", ["/venv/bin/python3", "/venv/bin/jaxforce", "sweep", "--lhs", "8"])
    assert command_line() == ["jaxforce", "sweep", "--lhs", "8"]
    monkeypatch.setattr(sys, "argv", ["/repo/tuning/compare.py", "--seeds", "1"])
    monkeypatch.setattr(sys, "orig_argv", ["python3", "-m", "tuning.compare", "--seeds", "1"])
    assert command_line() == ["python", "-m", "tuning.compare", "--seeds", "1"]
