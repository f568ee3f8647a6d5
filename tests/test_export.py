import json
import shutil
import subprocess

import jax
import numpy as np
import pytest

import jaxforce as jf
from jaxforce.cli import main
from jaxforce.export import c_names, to_c_header, to_yaml
from jaxforce.io import load_params, read_params_file, save_params


@pytest.fixture
def tuned(tmp_path):
    p = jf.controller("proposed").default_params()
    p = p.replace(gains=p.gains.replace(mu=12.345678901234567), rbf=p.rbf.replace(centres=p.rbf.centres + 0.125))
    path = tmp_path / "best.json"
    save_params(path, "proposed", p, Ts=1e-3, tuned_by="test")
    return path, p


def test_c_header_compiles_and_holds_the_values(tmp_path, tuned, capsys):
    path, p = tuned
    header = tmp_path / "jf_gains.h"
    assert main(["export", "--params", str(path), "--format", "c-header", "--out", str(header)]) == 0
    text = header.read_text()
    assert "#ifndef JAXFORCE_PARAMS_PROPOSED_H" in text and text.rstrip().endswith("*/")
    assert "#define JF_GAINS_MU 12.345678901234567 /* -, eq. 13 */" in text
    assert "static const double JF_RBF_CENTRES[27][3] = {" in text and "JF_SCHEMA_VERSION 2" in text
    assert str(path) in text and f'"{jf.__version__}"' in text
    cc = shutil.which("cc")
    if cc is None:
        pytest.skip("no C compiler")
    prog = tmp_path / "check.c"
    prog.write_text('#include <stdio.h>\n#include "jf_gains.h"\n#include "jf_gains.h"\n'
                    'int main(void) { printf("%.17g %.17g %d %.17g\\n", JF_GAINS_MU, JF_RBF_CENTRES[26][2], '
                    "JF_RBF_CENTRES_DIM0, JF_TS); return 0; }\n")
    exe = tmp_path / "check"
    subprocess.run([cc, "-std=c99", "-Wall", "-Werror", "-o", str(exe), str(prog)], check=True, cwd=tmp_path)
    mu, c, n, Ts = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.split()
    assert float(mu) == float(p.gains.mu) and float(c) == float(np.asarray(p.rbf.centres)[26, 2])
    assert int(n) == 27 and float(Ts) == 1e-3


def test_json_export_round_trips_and_yaml_parses(tmp_path, tuned, capsys):
    path, p = tuned
    assert main(["export", "--params", str(path), "--format", "json"]) == 0
    out = tmp_path / "again.json"
    out.write_text(capsys.readouterr().out)
    doc = json.loads(out.read_text())
    assert doc["units"]["gains.alpha"] == "s" and doc["Ts"] == 1e-3 and doc["source"] == str(path)
    _, q = load_params(out)
    assert float(q.gains.mu) == float(p.gains.mu)
    yaml_text = to_yaml(read_params_file(path))
    assert "alpha: 0.01  # s, eq. 13" in yaml_text
    yaml = pytest.importorskip("yaml")
    y = yaml.safe_load(yaml_text)
    assert y["params"]["gains"]["mu"] == float(p.gains.mu) and y["schema_version"] == 2
    np.testing.assert_array_equal(np.asarray(y["params"]["rbf"]["centres"]), np.asarray(p.rbf.centres))


def test_export_refuses_to_overwrite_other_content(tmp_path, tuned, capsys):
    path, _ = tuned
    out = tmp_path / "g.h"
    out.write_text("mine")
    assert main(["export", "--params", str(path), "--format", "c-header", "--out", str(out)]) == 2
    assert "--force" in capsys.readouterr().err and out.read_text() == "mine"
    assert main(["export", "--params", str(path), "--format", "c-header", "--out", str(out), "--force"]) == 0


def test_export_refuses_gains_that_fail_property_1(tmp_path, capsys):
    p = jf.controller("proposed").default_params()
    save_params(tmp_path / "p.json", "proposed", p.replace(gains=p.gains.replace(mu=-1.0)))
    assert main(["export", "--params", str(tmp_path / "p.json"), "--format", "c-header"]) == 2
    err = capsys.readouterr().err
    assert "Hurwitz test of Property 1" in err and "--allow-unstable" in err and err.count("\n") == 1
    assert main(["export", "--params", str(tmp_path / "p.json"), "--format", "c-header", "--allow-unstable"]) == 0
    assert "#define JF_GAINS_MU -1.0" in capsys.readouterr().out


def test_c_names_keep_case_only_when_upper_case_collides(tmp_path):
    assert c_names(["gains.mu", "k1", "K1"]) == {"gains.mu": "JF_GAINS_MU", "k1": "JF_k1", "K1": "JF_K1"}
    save_params(tmp_path / "p.json", "mfitsmc", jf.controller("mfitsmc").default_params())
    text = to_c_header(read_params_file(tmp_path / "p.json"))
    assert "#define JF_k1 50.0 /* 1/s, baseline ii */" in text and "#define JF_K1 1.0 " in text


def test_the_yaml_export_reads_back_as_a_parameter_file(tmp_path, tuned, capsys):
    # jaxforce export --format yaml -> --params: the same gains, exactly; the file names its controller
    pytest.importorskip("yaml")
    path, p = tuned
    y = tmp_path / "gains.yaml"
    assert main(["export", "--params", str(path), "--format", "yaml", "--out", str(y)]) == 0
    name, back = load_params(y)
    assert name == "proposed"
    for a, b in zip(jax.tree_util.tree_leaves(back), jax.tree_util.tree_leaves(p)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    pid = tmp_path / "pid.json"
    save_params(pid, "pid_dob", jf.controller("pid_dob").default_params())
    out = tmp_path / "run"
    assert main(["simulate", "--params", str(pid), "--duration", "0.05", "--no-plot", "--json", "--out", str(out)]) == 0
    assert json.loads(capsys.readouterr().out)["controller"] == "pid_dob"  # no --controller: the file's
    assert main(["simulate", "--controller", "proposed", "--params", str(pid), "--duration", "0.05", "--out",
                 str(tmp_path / "r2")]) == 2
    assert "is for controller 'pid_dob', not 'proposed'" in capsys.readouterr().err


SHIPPED = "tuning/results/tissue_box/proposed/best_params.json"  # certified: true, passes the nominal certificate


@pytest.fixture
def limit_cycling(tmp_path):
    # the shipped set with alpha = 1 s, beta = 1e5 1/s: Hurwitz, but the sampled loop's radius is 1.5-4.3
    doc = json.loads(open(SHIPPED).read())
    doc["params"]["gains"].update(alpha=1.0, beta=1e5)
    path = tmp_path / "ab.json"
    path.write_text(json.dumps(doc))
    return path


def test_export_refuses_gains_that_pass_hurwitz_but_fail_the_certificate(tmp_path, limit_cycling, capsys):
    out = tmp_path / "ab.h"
    assert main(["export", "--params", str(limit_cycling), "--format", "c-header", "--out", str(out)]) == 2
    cap = capsys.readouterr()
    assert not out.exists() and cap.out == ""
    assert cap.err.count("\n") == 1 and "sampled-loop radius" in cap.err and "at 0.1 N" in cap.err
    assert "allowed: < 1" in cap.err and "--allow-unstable" in cap.err and "Hurwitz" not in cap.err
    for fmt in ("json", "yaml"):
        assert main(["export", "--params", str(limit_cycling), "--format", fmt]) == 2
        assert capsys.readouterr().out == ""


def test_allow_unstable_writes_the_warning_into_every_format(tmp_path, limit_cycling, capsys):
    out = tmp_path / "ab.h"
    assert main(["export", "--params", str(limit_cycling), "--format", "c-header", "--out", str(out),
                 "--allow-unstable"]) == 0
    assert "WARNING: NOT CERTIFIED" in capsys.readouterr().err
    warn = [ln for ln in out.read_text().splitlines() if "WARNING" in ln]
    assert len(warn) == 1 and warn[0].startswith("/* WARNING: NOT CERTIFIED") and warn[0].endswith("*/")
    assert "sampled-loop radius" in warn[0]
    assert main(["export", "--params", str(limit_cycling), "--format", "yaml", "--allow-unstable"]) == 0
    y = capsys.readouterr().out.splitlines()
    assert y[1].startswith("# WARNING: NOT CERTIFIED") and "sampled-loop radius" in y[1]
    assert main(["export", "--params", str(limit_cycling), "--format", "json", "--allow-unstable"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["certified"] is False and "sampled-loop radius" in doc["note"]
    again = tmp_path / "again.json"
    again.write_text(json.dumps(doc))
    assert main(["export", "--params", str(again)]) == 2  # the warning survives a re-export
    assert "not certified on its tuning worlds" in capsys.readouterr().err


def test_a_file_marked_certified_false_is_refused(tmp_path, capsys):
    doc = json.loads(open(SHIPPED).read())
    doc.update(certified=False, worst_radius={"train": 0.99, "heldout": 1.013})
    path = tmp_path / "uncertified.json"
    path.write_text(json.dumps(doc))
    assert main(["export", "--params", str(path), "--format", "c-header"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not certified on its tuning worlds" in err and "heldout 1.013" in err
    assert main(["export", "--params", str(path), "--format", "c-header", "--allow-unstable"]) == 0
    cap = capsys.readouterr()
    assert "/* WARNING: NOT CERTIFIED" in cap.out and "tuning worlds" in cap.out and "WARNING" in cap.err


@pytest.mark.parametrize("flag", ["false", 0, "no", "yes"])
def test_a_certified_flag_that_is_not_a_boolean_is_refused(tmp_path, capsys, flag):
    # a string "false" used to pass as certified: only the JSON boolean false was refused
    doc = json.loads(open(SHIPPED).read())
    doc["certified"] = flag
    path = tmp_path / "p.json"
    path.write_text(json.dumps(doc))
    assert main(["export", "--params", str(path), "--allow-unstable"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"certified = {flag!r}; allowed: true, false or null" in err


def test_a_bad_out_is_refused_before_the_certificate(tmp_path, capsys, monkeypatch):
    import jaxforce.export as ex

    def never(*a, **k):
        raise AssertionError("the certificate was computed before --out was checked")

    monkeypatch.setattr(ex, "certificate_problems", never)
    (tmp_path / "file").write_text("x")
    for out, words in ((tmp_path, "is a folder"), (tmp_path / "file" / "x.h", "is a file"),
                       (tmp_path / "none" / "x.h", "does not exist")):
        assert main(["export", "--params", SHIPPED, "--format", "c-header", "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and words in err, err


def test_a_certified_shipped_file_exports_without_warning(tmp_path, capsys):
    out = tmp_path / "jf_gains.h"
    assert main(["export", "--params", SHIPPED, "--format", "c-header", "--out", str(out)]) == 0
    assert "WARNING" not in capsys.readouterr().err and "WARNING" not in out.read_text()
    assert main(["export", "--params", SHIPPED, "--format", "json"]) == 0
    cap = capsys.readouterr()
    assert json.loads(cap.out)["certified"] is True and "WARNING" not in cap.err + cap.out


def test_the_certificate_verdicts_are_the_tuners():
    from jaxforce.export import CERTIFICATE_VERDICTS

    cert = pytest.importorskip("tuning.certify")
    assert cert.CERTIFICATE_VERDICTS is CERTIFICATE_VERDICTS and "euler" not in CERTIFICATE_VERDICTS
