"""Every code block of README.md runs, at tiny scale: Python blocks each in a fresh namespace (so a block
that uses a name it does not define fails), the `warpfibre` command lines through the CLI, in README
order, in one working folder. Sizes are scaled down by text substitutions that must each apply."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from warpfibre.cli import main

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"

# README text -> its tiny-scale stand-in; every one must occur in the README
TINY = {
    "wf.voronoi(n_seeds=5000, width=70.0, seed=1)": "wf.voronoi(n_seeds=80, width=8.0, seed=1)",
    "wf.mikado(n_fibres=2000, length=10.0, width=40.0, seed=1)": "wf.mikado(n_fibres=120, length=1.0, width=2.5, seed=1)",
    "with_inclusion(length=30.0,": "with_inclusion(length=3.0,",
}
# examples/voronoi.toml -> tiny: a smaller box, two angles, two realisations
TINY_SCENE = {"width_over_lc = 100.0": "width_over_lc = 10.0", "length_over_lc = 50.0": "length_over_lc = 4.0",
              "realisations = 20": "realisations = 2", "num = 9 }": "num = 2 }"}
# bash blocks that are not run, by their first line, and why
NOT_RUN = {
    'pip install -e ".[test]" && warpfibre': "installs the package and runs the test suite itself",
    'pip install -e ".[pardiso]"': "installs optional extras (system packages, GPU wheels)",
}


def _blocks() -> list[tuple[str, str]]:
    return re.findall(r"```(\w+)\n(.*?)```", README.read_text(), flags=re.S)


def _tiny(code: str, table: dict) -> str:
    for old, new in table.items():
        code = code.replace(old, new)
    return code


def test_every_substitution_applies():
    text = README.read_text()
    assert [k for k in TINY if k not in text] == []
    scene = (ROOT / "examples" / "voronoi.toml").read_text()
    assert [k for k in TINY_SCENE if k not in scene] == []


def test_every_readme_block_runs(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "examples").mkdir()
    (tmp_path / "examples" / "voronoi.toml").write_text(_tiny((ROOT / "examples" / "voronoi.toml").read_text(),
                                                              TINY_SCENE))
    ran = {"python": 0, "cli": 0}
    for lang, code in _blocks():
        if lang == "bash":
            first = code.strip().splitlines()[0]
            if any(first.startswith(k) for k in NOT_RUN):
                continue
            for line in code.strip().splitlines():
                argv = shlex.split(line, comments=True)
                assert argv and argv[0] == "warpfibre", f"README bash line not runnable here: {line!r}"
                assert main(argv[1:]) == 0, line
                ran["cli"] += 1
        elif lang == "python":
            ns: dict = {"__name__": "readme"}
            exec(compile(_tiny(code, TINY), "README.md", "exec"), ns)  # noqa: S102 - the README's own code
            ran["python"] += 1
            if "res" in ns and "net" in ns:  # the exported arrays are the solved network's (walls cut, pruned)
                res, net = ns["res"], ns["net"]
                assert net is res.network and net.segments.shape[0] == res.segment_energy.shape[0]
                assert net.nodes.shape[0] == res.displacement.shape[0]
        else:
            pytest.fail(f"README block in {lang!r}: not run by this test")
    assert ran == {"python": 3, "cli": 4}
    out = capsys.readouterr().out
    assert "estimated per solve" in out and "r0.vtk" in out
    assert (tmp_path / "voronoi.zarr").is_dir() and (tmp_path / "r0.vtk").is_file()
