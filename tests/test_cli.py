"""The command line, end to end in subprocesses (they inherit WARP_CACHE_PATH from conftest)."""

from __future__ import annotations

import numpy as np
import xarray as xr

from tests.run_helpers import cli, tiny_scene
from warpfibre.cli import main


def test_validate_ok_and_bad(tmp_path, capsys):
    good = tiny_scene(tmp_path)
    assert main(["validate", str(good)]) == 0
    assert "ok" in capsys.readouterr().out
    bad = tmp_path / "bad.toml"
    bad.write_text(good.read_text().replace("lb_over_lc = 1e-2", "lb_over_lc = 1e-2\nkapa = 2.0"))
    assert main(["validate", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "materials.kapa: unknown key; did you mean 'kappa'?" in err
    assert main(["validate", "warpfibre/scene/default.toml"]) == 0


def test_run_show_export(tmp_path):
    scene = tiny_scene(tmp_path, realisations=2, angles=[0.0, 45.0])
    out = tmp_path / "res.zarr"
    r = cli("run", scene, "--out", out)
    assert "4 ok, 0 failed" in r.stdout and "realisations" in r.stderr  # tqdm bar on stderr
    ds = xr.open_zarr(out)
    assert ds.dH_over_H0.dims == ("point", "realisation") and np.isfinite(ds.dH_over_H0.values).all()
    r = cli("show", out, "--figure", tmp_path / "fig.png")
    assert "dH_over_H0" in r.stdout and "±" in r.stdout and "2/2" in r.stdout
    assert (tmp_path / "fig.png").stat().st_size > 1000
    vtk = tmp_path / "net.vtk"
    r = cli("export", out, "--realisation", "1", "--point", "1", "--vtk", vtk, "--scale", "1000")
    text = vtk.read_text()
    assert text.startswith("# vtk DataFile Version 3.0") and "LINES" in text and "SCALARS family int 1" in text
    assert "SCALARS energy_bend double 1" in text and "VECTORS displacement double" in text
    # another scene into the same store is refused, --overwrite replaces it
    other = tiny_scene(tmp_path, realisations=1, name="other.toml")
    r = cli("run", other, "--out", out, "--quiet", check=False)
    assert r.returncode == 2 and "different scene" in r.stderr
    r = cli("run", other, "--out", out, "--quiet", "--overwrite")
    assert "2 ok" in r.stdout and xr.open_zarr(out).sizes["realisation"] == 1


def test_export_recomputes_fields_and_matches_stored(tmp_path):
    from warpfibre.cli import write_vtk  # noqa: F401 - the writer used by export
    from warpfibre.run import realisation_network, run_scene
    from warpfibre.store import open_store

    scene = tiny_scene(tmp_path, outputs=["energies", "segment_energy"], realisations=1, angles=[30.0])
    run_scene(scene, tmp_path / "r.zarr", progress=False)
    st = open_store(tmp_path / "r.zarr")
    res = realisation_network(st.scene, 0, 0)
    np.testing.assert_array_equal(res.segment_energy, st.point_fields(0, 0)["segment_energy"])


def _has_cuda() -> bool:
    from warpfibre.solve.operator import init_warp

    init_warp()
    import warp as wp

    return wp.is_cuda_available()


def test_validate_cuda_device_on_a_machine_without_gpu(tmp_path, capsys):
    """Real check on this machine (no monkeypatch); skipped where a GPU exists."""
    import pytest

    if _has_cuda():
        pytest.skip("this machine has a CUDA device")
    good = tiny_scene(tmp_path)
    cuda = tmp_path / "cuda.toml"
    cuda.write_text(good.read_text() + '\n[solver]\ndevice = "cuda"\n')
    assert main(["validate", str(cuda)]) == 2
    err = capsys.readouterr().err
    assert 'solver.device = "cuda": no CUDA device is available on this machine' in err
    auto = tmp_path / "auto.toml"
    auto.write_text(good.read_text() + '\n[solver]\ndevice = "auto"\n')
    assert main(["validate", str(auto)]) == 0
    cap = capsys.readouterr()
    assert "ok" in cap.out and "warning" in cap.err and "run on the CPU" in cap.err


def test_export_scale_must_be_finite(tmp_path, capsys):
    """--scale nan used to write NaN coordinates into the VTK file."""
    import math

    import pytest

    from warpfibre.errors import InputError
    from warpfibre.cli import write_vtk

    scene = tiny_scene(tmp_path, realisations=1, angles=[0.0])
    out = tmp_path / "res.zarr"
    assert main(["run", str(scene), "--out", str(out), "--quiet"]) == 0
    capsys.readouterr()
    for bad in ("nan", "inf", "-inf"):
        vtk = tmp_path / f"bad_{bad}.vtk"
        assert main(["export", str(out), "--realisation", "0", "--vtk", str(vtk), f"--scale={bad}"]) == 2
        assert "--scale" in capsys.readouterr().err and not vtk.exists()
    vtk = tmp_path / "ok.vtk"
    assert main(["export", str(out), "--realisation", "0", "--vtk", str(vtk), "--scale", "0"]) == 0
    text = vtk.read_text()
    pts = text.split("POINTS ")[1].split("LINES")[0].splitlines()[1:]
    xy = np.array([[float(v) for v in line.split()] for line in pts if line.strip()])
    assert xy.size and np.isfinite(xy).all()
    from warpfibre.store import open_store

    net = open_store(out).network(0, 0)
    if net is not None:  # scale 0 draws the undeformed network: first points are the nodes of node i
        np.testing.assert_allclose(xy[0::2, :2], net.nodes[net.segments[:, 0]], atol=1e-11)
    with pytest.raises(InputError, match="scale"):
        write_vtk(tmp_path / "x.vtk", net, np.zeros((1, 3)), None, math.nan)
