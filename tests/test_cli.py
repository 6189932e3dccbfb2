"""Tests for the isph command line: sub-commands, ``isph run`` against ``python script``."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import textwrap
import types
from pathlib import Path

import numpy as np
import pytest

from isph.apps import cli
from isph.io import latest_checkpoint, load_checkpoint

TESTS = Path(__file__).resolve().parent


def isph_command() -> list[str]:
    """The installed console script, else the module."""
    exe = Path(sys.executable).parent / "isph"
    return [str(exe)] if exe.is_file() else [sys.executable, "-m", "isph.apps.cli"]


CASE = """\
import json
import re
import sys
from pathlib import Path

first_path = sys.path[0]
sys.path.insert(0, {tests!r})
from tiny_scenes import taylor_green

from isph.apps.case import case_arguments, run_case

args = case_arguments("a tiny case", {{"case": "tiny", "t_end": 0.1}}).parse_args()
summary = run_case(taylor_green(), args,
                   validate=lambda sim: {{"final_energy": sim.records[-1].kinetic_energy}})
seen = {{"argv": sys.argv, "name": __name__, "path0": first_path}}
Path(args.out, "seen.json").write_text(json.dumps(seen))
"""


def test_help_lists_the_commands():
    proc = subprocess.run([*isph_command(), "--help"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0
    listed = re.findall(r"^    (\w+)", proc.stdout, flags=re.MULTILINE)
    assert listed == ["run", "verify", "stress", "study", "figures", "bench"]


def test_isph_run_equals_python_script(tmp_path):
    script = tmp_path / "tiny_case.py"
    script.write_text(CASE.format(tests=str(TESTS)))
    options = ["--output-every", "0.05", "--quiet"]
    direct = subprocess.run(
        [sys.executable, str(script), "--out", str(tmp_path / "a"), *options],
        capture_output=True, text=True, timeout=120, cwd=tmp_path,
    )  # fmt: skip
    via_cli = subprocess.run(
        [*isph_command(), "run", str(script), "--out", str(tmp_path / "b"), *options],
        capture_output=True, text=True, timeout=120, cwd=tmp_path,
    )  # fmt: skip
    assert direct.returncode == via_cli.returncode == 0, direct.stderr + via_cli.stderr
    a, b = (json.loads((tmp_path / d / "summary.json").read_text()) for d in "ab")
    for key in ("case", "particles", "steps", "t", "validation", "active_effects", "status"):
        assert a[key] == b[key], key
    seen_a, seen_b = (json.loads((tmp_path / d / "seen.json").read_text()) for d in "ab")
    assert seen_a["name"] == seen_b["name"] == "__main__"
    assert seen_a["path0"] == seen_b["path0"] == str(tmp_path)
    assert seen_a["argv"] == [str(script), "--out", str(tmp_path / "a"), *options]
    assert seen_b["argv"] == [str(script), "--out", str(tmp_path / "b"), *options]
    arrays_a, _ = load_checkpoint(latest_checkpoint(tmp_path / "a" / "checkpoints"))
    arrays_b, _ = load_checkpoint(latest_checkpoint(tmp_path / "b" / "checkpoints"))
    assert arrays_a.keys() == arrays_b.keys()
    for k in arrays_a:
        if not k.startswith("records.timings"):
            np.testing.assert_array_equal(arrays_a[k], arrays_b[k], err_msg=k)
    # a run stopped half-way and resumed in another process ends in the same state
    for argv in (
        ["--out", str(tmp_path / "c"), "--t-end", "0.05"],
        ["--resume", str(tmp_path / "c")],
    ):
        proc = subprocess.run(
            [*isph_command(), "run", str(script), *argv, *options],
            capture_output=True, text=True, timeout=120, cwd=tmp_path,
        )  # fmt: skip
        assert proc.returncode == 0, proc.stderr
    arrays_c, meta_c = load_checkpoint(latest_checkpoint(tmp_path / "c" / "checkpoints"))
    assert meta_c["t"] == 0.1
    for k in arrays_a:
        if not k.startswith("records.timings"):
            np.testing.assert_array_equal(arrays_c[k], arrays_a[k], err_msg=k)
    # the case's own --help through isph run
    helped = subprocess.run([*isph_command(), "run", str(script), "--help"],
                            capture_output=True, text=True, timeout=60)  # fmt: skip
    assert helped.returncode == 0 and "a tiny case" in helped.stdout
    assert "--checkpoint-every" in helped.stdout


def test_run_passes_the_exit_status_and_restores_argv(tmp_path):
    script = tmp_path / "exits.py"
    script.write_text("import sys\nassert __name__ == '__main__'\nsys.exit(int(sys.argv[1]))\n")
    argv = list(sys.argv)
    with pytest.raises(SystemExit) as info:
        cli.main(["run", str(script), "3"])
    assert info.value.code == 3 and sys.argv == argv
    with pytest.raises(SystemExit) as info:
        cli.main(["run", str(script), "0"])
    assert info.value.code == 0
    ok = tmp_path / "ok.py"
    ok.write_text(
        textwrap.dedent("""\
        import sys
        from pathlib import Path
        Path(sys.argv[1]).write_text(" ".join(sys.argv[2:]))
    """)
    )
    assert cli.main(["run", str(ok), str(tmp_path / "got"), "--nx", "4"]) == 0
    assert (tmp_path / "got").read_text() == "--nx 4"


def test_a_setting_the_scene_refuses_is_one_line_and_status_2(capsys, tmp_path):
    """`isph run cases/lid_driven_cavity.py --cfl 5` printed a 29-line traceback: now the
    setting named in one line, exit status 2 (as argparse's own errors), nothing run;
    the same for a scene file whose scene is wrong."""
    case = TESTS.parent / "cases" / "lid_driven_cavity.py"
    out = tmp_path / "cavity"
    with pytest.raises(SystemExit) as info:
        cli.main(["run", str(case), "--nx", "8", "--cfl", "5", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert info.value.code == 2 and len(err) == 1
    assert "scene.time.cfl" in err[0] and "5" in err[0]
    assert not (out / "summary.json").exists()
    bad = tmp_path / "bad.json"
    scene = {"name": "bad", "dim": 2, "dx": 0.1, "domain": [[0, 0], [1, 1]],
             "fluid": [{"lo": [0, 0], "hi": [1, 1]}], "time": {"cfl": 7}}  # fmt: skip
    bad.write_text(json.dumps(scene))
    assert cli.main(["run", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("isph run: ") and "cfl" in err[0]


def test_run_of_a_missing_script(capsys, tmp_path):
    assert cli.main(["run", str(tmp_path / "nope.py")]) == 2
    assert "no such case script" in capsys.readouterr().err


def test_study_without_the_module(capsys, monkeypatch):
    monkeypatch.setattr(cli.importlib.util, "find_spec", lambda name: None)
    assert cli.main(["study", "--anything"]) == 2
    assert "isph study is not available yet" in capsys.readouterr().err


def test_study_hands_over_every_argument(monkeypatch):
    got = []
    fake = types.ModuleType("isph.apps.studies.command")
    fake.main = lambda argv: got.append(argv) or 0
    monkeypatch.setitem(sys.modules, "isph.apps.studies.command", fake)
    monkeypatch.setattr(cli.importlib.util, "find_spec", lambda name: object())
    assert cli.main(["study", "--help", "poisson", "-n", "3"]) == 0
    assert got == [["--help", "poisson", "-n", "3"]]


def test_no_command_prints_help(capsys):
    assert cli.main([]) == 2
    assert "run" in capsys.readouterr().out


def test_unknown_command_is_an_error(capsys):
    with pytest.raises(SystemExit) as info:
        cli.main(["frobnicate"])
    assert info.value.code == 2 and "invalid choice" in capsys.readouterr().err
