"""Ensemble execution: correctness against a direct solve, shared base solves, failures, dask, kill + resume."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

import warpfibre as wf
from tests._helpers.runs import TINY, assert_same_results, tiny_scene
from warpfibre.geometry import network_stats, voronoi
from warpfibre.run import run_scene, solve_realisation
from warpfibre.scene import load_scene
from warpfibre.errors import InputError
from warpfibre.store import FAILED, LOCK_NAME, OK, ResultStore, StoreMismatch, open_store


def test_serial_run_matches_direct_shear(tmp_path):
    scene = tiny_scene(tmp_path, realisations=2, angles=[0.0, 45.0])
    s = run_scene(scene, tmp_path / "r.zarr", progress=False)
    assert (s.done, s.failed, s.skipped) == (4, 0, 0)
    ds = xr.open_zarr(tmp_path / "r.zarr")
    # realisation 1 = seed 8, point 1 = 45 degrees, rebuilt by hand
    base = voronoi(n_seeds=round((2 * 10 / 3) ** 2), width=10.0, seed=8)
    lc = network_stats(base).l_c
    kappa = (1e-2 * lc) ** 2
    comp = base.with_inclusion(length=4.0 * lc, angle=np.pi / 4, mu=1e3, kappa=1e3 * (1e2 * np.sqrt(kappa)) ** 2)
    h0 = wf.shear(base, 1e-5, 1.0, kappa, outputs=()).energy.total
    h = wf.shear(comp, 1e-5, 1.0, kappa, outputs=()).energy
    assert float(ds.l_c[1, 1]) == lc
    assert float(ds.H0[1, 1]) == pytest.approx(h0, rel=1e-12)
    assert float(ds.H[1, 1]) == pytest.approx(h.total, rel=1e-12)
    assert float(ds.dH_over_H0[1, 1]) == pytest.approx(h.total / h0 - 1, rel=1e-10)
    assert ds.energy.sel(family="inclusion", mode="bend")[1, 1] == pytest.approx(h.inclusion.bend, rel=1e-12)
    # the base network (H0) is shared by the sweep: identical at both angles
    assert np.array_equal(ds.H0[0].values, ds.H0[1].values) and np.array_equal(ds.l_c[0].values, ds.l_c[1].values)
    assert (ds.status.values == OK).all()
    assert (ds.result_status.values == "ok").all()  # the post-solve checks of every point (docs/solver.md)
    # re-running skips everything
    s2 = run_scene(scene, tmp_path / "r.zarr", progress=False)
    assert (s2.done, s2.skipped) == (0, 4)


def test_base_solve_is_shared(tmp_path, monkeypatch):
    import warpfibre.run as run

    calls = []
    real = run._solve
    monkeypatch.setattr(run, "_solve", lambda *a, **k: calls.append(1) or real(*a, **k))
    scene = load_scene(tiny_scene(tmp_path, realisations=1, angles=[0.0, 30.0, 60.0]))
    st = ResultStore.prepare(tmp_path / "r.zarr", scene)
    out = solve_realisation(scene, st, 0)
    assert out["ok"] == 3 and len(calls) == 4  # one base solve + three composites


def test_failure_is_recorded_and_run_goes_on(tmp_path):
    p = tmp_path / "f.toml"
    p.write_text("""
[network]
kind = "mikado"
[network.mikado]
n_fibres = 60
length = 1.0
width = 3.0
[materials]
kappa = 1e-6
[ensemble]
realisations = 2
[sweep]
"network.mikado.n_fibres" = [4, 200]
""")
    s = run_scene(p, tmp_path / "r.zarr", progress=False)
    assert (s.done, s.failed) == (2, 2)
    st = open_store(tmp_path / "r.zarr")
    assert (st.status()[0] == FAILED).all() and (st.status()[1] == OK).all()
    assert "NetworkCannotBearShear" in st.reasons()[0, 1]
    assert "failed" in str(s)
    # failed points are finished work: a rerun does not redo them
    assert run_scene(p, tmp_path / "r.zarr", progress=False).skipped == 4
    # unless asked to: the failed points are solved again (they fail again, for the same reason), the others kept
    again = run_scene(p, tmp_path / "r.zarr", progress=False, retry_failed=True)
    assert (again.done, again.failed, again.skipped) == (0, 2, 2)
    assert (st.status()[0] == FAILED).all() and "NetworkCannotBearShear" in open_store(tmp_path / "r.zarr").reasons()[0, 1]


def test_retry_failed_solves_a_point_that_failed_for_a_passing_reason(tmp_path):
    """A point recorded as failed (as a run out of device memory leaves it) is solved by --retry-failed and its
    reason cleared; the finished points are not redone."""
    scene = tiny_scene(tmp_path, realisations=1, angles=[0.0, 45.0])
    out = tmp_path / "t.zarr"
    first = run_scene(scene, out, progress=False)
    st = open_store(out, mode="r+")
    st.write_failure(0, 1, "cuDSSError: ALLOC_FAILED (2)")  # what an exhausted GPU left behind
    ok_before = open_store(out).dataset()["dH_over_H0"].values.copy()
    assert run_scene(scene, out, progress=False).skipped == first.done
    again = run_scene(scene, out, progress=False, retry_failed=True)
    assert (again.done, again.failed) == (1, 0)
    st = open_store(out)
    assert (st.status() == OK).all() and st.reasons()[1, 0] == ""
    np.testing.assert_array_equal(st.dataset()["dH_over_H0"].values, ok_before)


def _probe_hook(solve):
    """A solve hook that returns what it saw (used by the hook tests, serial and dask)."""
    res, base = solve.result, solve.base
    return {"where": np.array([solve.realisation, solve.point, solve.seed]),
            "segment_energy_sum": res.segment_energy.sum(), "n_nodes": res.displacement.shape[0],
            "H0": base.energy.total, "base_segments": base.model.network.n_segments,
            "inclusion_segments": int((solve.network.family == 1).sum()), "l_c": solve.scalars["l_c"]}


def test_hooks_see_each_solve_and_store_its_results(tmp_path):
    scene = tiny_scene(tmp_path, realisations=2, angles=[0.0, 45.0])
    seen = []

    def hook(solve):
        seen.append((solve.realisation, solve.point, solve.config["inclusion"]["angle_deg"]))
        return _probe_hook(solve)

    s = run_scene(scene, tmp_path / "r.zarr", progress=False, hooks={"probe": hook, "nothing": lambda solve: None})
    assert s.done == 4 and sorted(seen) == [(0, 0, 0.0), (0, 1, 45.0), (1, 0, 0.0), (1, 1, 45.0)]
    st = open_store(tmp_path / "r.zarr")
    ds = xr.open_zarr(tmp_path / "r.zarr")
    got = st.hook_results("probe")
    assert sorted(got) == [(0, 0), (0, 1), (1, 0), (1, 1)]
    for (k, i), r in got.items():
        assert list(r["where"]) == [k, i, 7 + k]
        assert float(r["segment_energy_sum"]) == pytest.approx(float(ds.H[i, k]), rel=1e-9)  # energies sum to H
        assert float(r["H0"]) == float(ds.H0[i, k]) and float(r["l_c"]) == float(ds.l_c[i, k])
        assert int(r["inclusion_segments"]) == int(ds.n_inclusion_segments[i, k]) > 0
    assert set(st.hook_results("nothing")) == set(got)  # None: stored as an empty group
    assert list(st.hook_results("probe", points=1)) == [(0, 1), (1, 1)]
    assert "segment_energy" not in st.point_fields(0, 0)  # the scene asked for no fields: none stored
    assert st.attrs["runs"][-1]["hooks"]["probe"].endswith("hook")
    # resumable: nothing to redo, the hook is not called again
    seen.clear()
    assert run_scene(scene, tmp_path / "r.zarr", progress=False, hooks={"probe": hook}).skipped == 4 and not seen
    # a new hook on a finished store: its points are re-solved (same numbers) so the hook sees every solve
    s3 = run_scene(scene, tmp_path / "r.zarr", progress=False, hooks={"probe": hook, "later": _probe_hook})
    assert (s3.done, s3.skipped) == (4, 0) and len(seen) == 4
    assert set(open_store(tmp_path / "r.zarr").hook_results("later")) == set(got)
    np.testing.assert_array_equal(xr.open_zarr(tmp_path / "r.zarr").H.values, ds.H.values)


def test_hook_errors(tmp_path):
    scene = tiny_scene(tmp_path, realisations=1, angles=[0.0])
    with pytest.raises(InputError, match="mapping"):
        run_scene(scene, tmp_path / "a.zarr", progress=False, hooks=_probe_hook)
    with pytest.raises(InputError, match="name"):
        run_scene(scene, tmp_path / "b.zarr", progress=False, hooks={"a/b": _probe_hook})

    def broken(solve):
        raise RuntimeError("bug in the study")

    with pytest.raises(RuntimeError, match="bug in the study"):  # a hook bug stops the run ...
        run_scene(scene, tmp_path / "c.zarr", progress=False, hooks={"x": broken})
    assert (open_store(tmp_path / "c.zarr").status() == 0).all()  # ... and leaves the point pending
    with pytest.raises(InputError, match="numeric"):
        run_scene(scene, tmp_path / "c.zarr", progress=False, hooks={"x": lambda solve: {"s": np.array(["a"])}})
    with pytest.raises(InputError, match="returned list"):
        run_scene(scene, tmp_path / "c.zarr", progress=False, hooks={"x": lambda solve: [1.0]})
    s = run_scene(scene, tmp_path / "c.zarr", progress=False, hooks={"x": lambda solve: {"one": 1.0}})
    assert s.done == 1 and float(open_store(tmp_path / "c.zarr").hook_results("x")[0, 0]["one"]) == 1.0


def test_overrides_are_recorded_as_the_scene_that_ran(tmp_path):
    import tomllib

    path = tiny_scene(tmp_path, realisations=3, angles=[0.0])
    scene = load_scene(path)
    over = scene.with_overrides({"ensemble.realisations": 1, "solver.options": {"refine": 2}})
    assert over.n_realisations == 1 and over.data["solver"]["options"] == {"refine": 2}
    assert over.fingerprint != scene.fingerprint and over.source == scene.source
    assert load_scene(over.text).fingerprint == over.fingerprint  # the text *is* the overridden scene
    assert over.overrides == {"ensemble.realisations": 1, "solver.options": {"refine": 2}}
    assert over.with_overrides({"solver.device": "cpu"}).overrides["ensemble.realisations"] == 1
    with pytest.raises(InputError, match="swept"):
        scene.with_overrides({"inclusion.angle_deg": 10.0})
    with pytest.raises(InputError, match="realisations"):  # re-validated
        scene.with_overrides({"ensemble.realisations": -1})
    s = run_scene(path, tmp_path / "r.zarr", progress=False, overrides={"ensemble.realisations": 1})
    assert s.n_realisations == 1 and s.done == 1
    st = open_store(tmp_path / "r.zarr")
    a = st.attrs
    assert a["scene_fingerprint"] == scene.with_overrides({"ensemble.realisations": 1}).fingerprint
    assert tomllib.loads(a["scene_toml"])["ensemble"]["realisations"] == 1
    assert a["scene_overrides"] == {"ensemble.realisations": 1} and st.scene.n_realisations == 1
    # resuming needs the same overrides (else it is another scene) ...
    assert run_scene(path, tmp_path / "r.zarr", progress=False, overrides={"ensemble.realisations": 1}).skipped == 1
    with pytest.raises(StoreMismatch):
        run_scene(path, tmp_path / "r.zarr", progress=False, overrides={"solver.options": {"refine": 2}})
    # ... except the realisation count: dropping that override grows the store to the file's 3 realisations
    s = run_scene(path, tmp_path / "r.zarr", progress=False)
    assert (s.done, s.skipped) == (2, 1) and open_store(tmp_path / "r.zarr").attrs["scene_overrides"] == {}


def test_dask_equals_serial(tmp_path, monkeypatch):
    from distributed import Client

    scene = tiny_scene(tmp_path, outputs=["energies", "segment_energy", "delta_theta"], realisations=3)
    run_scene(scene, tmp_path / "serial.zarr", progress=False, hooks={"probe": _probe_hook})
    tokens, submit = [], Client.submit
    monkeypatch.setattr(Client, "submit", lambda self, fn, *a, **k: tokens.append(a[5]) or submit(self, fn, *a, **k))
    s = run_scene(scene, tmp_path / "dask.zarr", workers=2, progress=False, hooks={"probe": _probe_hook})
    # the workers wrote under the parent's lock (its token, checked before every write); released after
    assert len(set(tokens)) == 1 and len(tokens[0]) == 32 and not (tmp_path / "dask.zarr" / LOCK_NAME).exists()
    assert s.done == 6 and "LocalCluster" in s.workers
    assert_same_results(tmp_path / "serial.zarr", tmp_path / "dask.zarr", rtol=1e-12)
    ha, hb = open_store(tmp_path / "serial.zarr").hook_results("probe"), open_store(tmp_path / "dask.zarr").hook_results("probe")
    assert ha.keys() == hb.keys() and len(ha) == 6  # hooks ran in the workers; their results were stored there
    for key in ha:
        for name in ha[key]:
            np.testing.assert_allclose(ha[key][name], hb[key][name], rtol=1e-12, err_msg=name)
    a, b = open_store(tmp_path / "serial.zarr"), open_store(tmp_path / "dask.zarr")
    np.testing.assert_allclose(a.point_fields(2, 1)["segment_energy"], b.point_fields(2, 1)["segment_energy"], rtol=1e-12)
    caches = os.path.join(os.environ["WARP_CACHE_PATH"], "workers")
    assert len([d for d in os.listdir(caches) if d.startswith("worker-")]) >= 2  # one kernel cache per worker


def _start(scene, out, env):
    e = dict(os.environ, **env)
    return subprocess.Popen([sys.executable, "-m", "warpfibre.cli", "run", str(scene), "--out", str(out), "--quiet"],
                            env=e, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _wait_for(pred, timeout=60.0):
    t0 = time.time()
    while time.time() - t0 < timeout:
        if pred():
            return True
        time.sleep(0.005)
    return False


def _readable(path):
    ds = xr.open_zarr(path, consolidated=False)
    ds.load()  # every chunk decodes
    return ds


def test_kill_and_resume_loses_nothing(tmp_path):
    scene = tiny_scene(tmp_path, outputs=["energies", "segment_energy"], realisations=4, angles=[0.0, 45.0])
    ref = tmp_path / "ref.zarr"
    run_scene(scene, ref, progress=False)
    out = tmp_path / "killed.zarr"
    slow = {"WARPFIBRE_TEST_WRITE_DELAY": "0.3", "WARPFIBRE_TEST_WRITE_MATCH": "energy", "WARPFIBRE_STORE_SYNC": "0"}
    kills, mid_write, done_before = 0, 0, []
    for attempt in range(3):
        proc = _start(scene, out, slow)
        if attempt == 1:  # somewhere between chunk writes
            _wait_for(lambda: (out / "status" / "c").exists() and any((out / "status" / "c").rglob("*")), 60)
            time.sleep(0.15)
        else:  # in the middle of a chunk write: a half-written temporary file exists
            # a delayed chunk of an energy array (not a coordinate chunk of the store's creation)
            assert _wait_for(lambda: out.exists() and any("energy" in str(p.relative_to(out))
                                                          for p in out.rglob("*.partial")), 60)
            mid_write += 1
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        kills += 1
        ds = _readable(out)  # the store stays readable after every kill
        status = ds.status.values
        done_before.append(int((status == OK).sum()))
        # whatever is marked complete is complete and equal to the uninterrupted run
        ref_ds = xr.open_zarr(ref)
        ok = status == OK
        np.testing.assert_array_equal(ds.H.values[ok], ref_ds.H.values[ok])
        np.testing.assert_array_equal(ds.energy.values[ok], ref_ds.energy.values[ok])
    assert kills == 3 and mid_write == 2
    assert done_before == sorted(done_before) and done_before[-1] < 8  # progress kept across kills
    r = subprocess.run([sys.executable, "-m", "warpfibre.cli", "run", str(scene), "--out", str(out), "--resume",
                        "--quiet"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert f"{done_before[-1]} already finished" in r.stdout
    assert not list(out.rglob("*.partial"))
    assert_same_results(ref, out)
    a, b = open_store(ref), open_store(out)
    for k in range(4):
        for i in range(2):
            np.testing.assert_array_equal(a.point_fields(k, i)["segment_energy"], b.point_fields(k, i)["segment_energy"])
    assert len(b.attrs["runs"]) >= 1


def test_existing_scheduler_address_equals_serial(tmp_path):
    """--scheduler ADDRESS: realisations go to an already running dask cluster."""
    from dask.distributed import LocalCluster

    scene = tiny_scene(tmp_path, outputs=["energies"], realisations=2)
    run_scene(scene, tmp_path / "serial.zarr", progress=False)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                      silence_logs=40) as cluster:
        s = run_scene(scene, tmp_path / "remote.zarr", scheduler=cluster.scheduler_address, progress=False)
    assert s.done == 4 and cluster.scheduler_address in s.workers
    assert_same_results(tmp_path / "serial.zarr", tmp_path / "remote.zarr", rtol=1e-12)


def test_gpu_worker_placement(tmp_path, monkeypatch):
    """workers='gpu': worker k is pinned to cuda:(k mod n_gpus), named workers stably; no GPU is refused."""
    import warpfibre.run as run_mod

    monkeypatch.setenv(run_mod.DEVICE_ENV, "")  # records the original (absent) state, restored after the test
    plugin = run_mod._WorkerSetupMixin(str(tmp_path / "caches"), None, gpus=2)
    devices = []
    for name in (0, 1, 2, 3, "tcp-worker-a", "tcp-worker-a"):
        monkeypatch.setenv("WARP_CACHE_PATH", "unset")
        plugin.setup(type("W", (), {"name": name})())
        devices.append(os.environ[run_mod.DEVICE_ENV])
    assert devices[:4] == ["cuda:0", "cuda:1", "cuda:0", "cuda:1"]
    assert devices[4] == devices[5]  # same named worker, same GPU
    assert os.environ["WARP_CACHE_PATH"].startswith(str(tmp_path / "caches"))  # private kernel cache
    monkeypatch.delenv(run_mod.DEVICE_ENV)
    monkeypatch.setattr(run_mod, "_gpu_count", lambda: 0)
    with pytest.raises(InputError, match="no CUDA device"):
        run_scene(tiny_scene(tmp_path), tmp_path / "gpu.zarr", workers="gpu", progress=False)
    assert not (tmp_path / "gpu.zarr").exists()  # refused before the store folder was made


def test_two_runs_on_one_store_one_is_refused(tmp_path):
    """The issue's race: a second `run` while the first is writing is refused; the first finishes intact."""
    scene = tiny_scene(tmp_path, outputs=["energies"], realisations=2, angles=[0.0])
    ref = tmp_path / "ref.zarr"
    run_scene(scene, ref, progress=False)
    out = tmp_path / "r.zarr"
    first = _start(scene, out, {"WARPFIBRE_STORE_SYNC": "0"})
    try:
        assert _wait_for(lambda: (out / LOCK_NAME).exists(), 120)
        first.send_signal(signal.SIGSTOP)  # the first run holds the lock, paused wherever it is
        second = subprocess.run([sys.executable, "-m", "warpfibre.cli", "run", str(scene), "--out", str(out),
                                 "--quiet"], capture_output=True, text=True)
        assert second.returncode == 2, second.stdout + second.stderr
        assert f"is being written by another run (pid {first.pid} on host" in second.stderr
    finally:
        first.send_signal(signal.SIGCONT)
    assert first.wait(120) == 0
    assert_same_results(ref, out)
    assert not (out / LOCK_NAME).exists()


def test_pcg_sweep_updates_one_preconditioner_per_realisation(tmp_path, monkeypatch):
    """A μ_i sweep on the PCG path builds its Schwarz preconditioner once per realisation and updates it
    at the other points, warm-starting each from the previous answer; the energies equal a direct run's."""
    import warpfibre.solve.preconditioners.update as upd

    made = []

    class Counting(upd.PreconditionerCache):
        def __init__(self, *a, **k):
            super().__init__(*a, **k)
            made.append(self)

    monkeypatch.setattr(upd, "PreconditionerCache", Counting)
    text = TINY.format(outputs='["energies"]', realisations=2, angles=[45.0]).replace(
        '"inclusion.angle_deg" = [45.0]', '"inclusion.mu_ratio" = [1e-3, 1.0, 1e3]')
    direct = tmp_path / "direct.toml"
    direct.write_text(text + '\n[solver]\nmethod = "direct"\n')
    pcg = tmp_path / "pcg.toml"
    pcg.write_text(text + '\n[solver]\nmethod = "pcg"\nrtol = 1e-12\n[solver.options]\npreconditioner = "schwarz"\n'
                   'target_dofs = 60\n')
    run_scene(direct, tmp_path / "d.zarr", progress=False)
    run_scene(pcg, tmp_path / "p.zarr", progress=False)
    a, b = xr.open_zarr(tmp_path / "d.zarr"), xr.open_zarr(tmp_path / "p.zarr")
    np.testing.assert_allclose(b.H.values, a.H.values, rtol=1e-8)
    assert (b.solver_iterations.values > 0).all()
    used = [c for c in made if c.builds or c.updates]
    assert len(used) == 2  # one per realisation
    assert all((c.builds, c.updates, c.warm_starts) == (1, 2, 2) for c in used)


def test_progress_counts_point_solves_as_they_finish(tmp_path, monkeypatch):
    """The bar steps once per point solve (not per realisation), serially and from dask workers: when a
    realisation's result arrives, every one of its points was already counted (dask: as worker events)."""
    import warpfibre.run as run_mod

    seen = []

    class Recording(run_mod._PointProgress):
        def __init__(self, total, enabled):
            super().__init__(total, enabled)
            seen.append(self)
            self.at_result = []

        def realisation(self, result, points):
            k = result["realisation"]  # which of its points were counted before the fallback below
            self.at_result.append((k, sorted(i for kk, i in self._seen if kk == k)))
            super().realisation(result, points)

    monkeypatch.setattr(run_mod, "_PointProgress", Recording)
    scene = tiny_scene(tmp_path, realisations=2, angles=[0.0, 30.0, 60.0])
    for workers in (None, 2):
        s = run_scene(scene, tmp_path / f"w{workers}.zarr", workers=workers, progress=True)
        bar = seen[-1]
        assert s.done == 6 and bar._bar.total == 6 and bar.n == 6
        assert sorted(bar.at_result) == [(0, [0, 1, 2]), (1, [0, 1, 2])], (workers, bar.at_result)


def test_stiffness_sweep_reuses_the_model_bit_for_bit(tmp_path, monkeypatch):
    """In a μ_i sweep (the tiny Figs. 7/8 scene) each later point of a realisation takes the previous point's
    model with new stiffnesses instead of building it again; its stored energies equal, bit for bit, those of
    the point solved on its own (a fresh build, :func:`realisation_network`)."""
    import warpfibre.model.network_model as nm
    from warpfibre.run import realisation_network, run_scene
    from warpfibre.scene import load_scene
    from warpfibre.store import open_store

    scene = load_scene(Path(__file__).parents[1] / "studies/paper/scenes/fig7_8_mu_sweep_tiny.toml")
    scene = scene.with_overrides({"ensemble.realisations": 1})
    reused = []
    original = nm.with_materials
    monkeypatch.setattr(nm, "with_materials", lambda *a, **k: reused.append(1) or original(*a, **k))
    run_scene(scene, tmp_path / "s.zarr", progress=False)
    monkeypatch.setattr(nm, "with_materials", original)
    assert len(reused) >= 12  # 4 sets × 3 later μ_i points
    ds = open_store(tmp_path / "s.zarr").dataset()
    mu_points = [i for i in range(scene.n_points) if scene.point_config(i)["inclusion"]["mu_ratio"] > 1e-4]
    for p in mu_points[::3]:  # later points of their μ_i sets: solved on the reused model
        alone = realisation_network(scene, 0, p)
        assert ds["H"].values[p, 0] == alone.energy.total, p
        assert ds["G_stress"].values[p, 0] == alone.G_stress, p


def test_networks_generated_ahead_are_the_realisations(tmp_path):
    """The serial runner generates the next realisation's networks in a thread while this one solves: they
    are that realisation's, bit for bit (they depend on its seed alone), one per network configuration."""
    from warpfibre.run import _generate, _key, base_networks

    scene = load_scene(tiny_scene(tmp_path, realisations=2))
    nets = base_networks(scene, 1, range(scene.n_points))
    resolved = scene.point_config(0)["network_resolved"]
    net, l_c = nets[_key(resolved)]
    again = _generate(resolved, scene.seed(1))
    assert len(nets) == 1 and np.array_equal(net.nodes, again.nodes) and np.array_equal(net.segments, again.segments)
    assert l_c > 0


def test_informational_check_causes_are_counted_not_warned(tmp_path):
    """A study does not warn per solve for causes that leave G trustworthy (force-moduli-inexact: the tiny
    Fig. 5 scene's vertical stiff inclusion clamped by both walls); it counts them in the run summary, and
    each point's result_status says so. Other warnings pass through."""
    import warnings

    from warpfibre.run import run_scene
    from warpfibre.scene import load_scene
    from warpfibre.solve.checks import ResultCheckWarning
    from warpfibre.store import open_store

    scene = load_scene(Path(__file__).parents[1] / "studies/paper/scenes/fig5_angle_tiny.toml")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        summary = run_scene(scene, tmp_path / "s.zarr", progress=False)
    assert not [w for w in caught if issubclass(w.category, ResultCheckWarning)]
    status = open_store(tmp_path / "s.zarr").dataset()["result_status"].values
    n = int((status == "force-moduli-inexact").sum())
    assert n >= 1 and summary.checks == {"force-moduli-inexact": n}
    assert f"{n} solve(s) force-moduli-inexact" in str(summary)


def test_counted_checks_pass_other_warnings_on_once():
    import warnings

    from warpfibre.run import _counted_checks
    from warpfibre.solve.checks import ResultCheckWarning

    def solve():
        warnings.warn(ResultCheckWarning("shear result status 'force-moduli-inexact': ...", "force-moduli-inexact"))
        warnings.warn("a cluster was pruned", UserWarning)
        warnings.warn(ResultCheckWarning("shear result status 'moduli-disagree': ...", "moduli-disagree"))
        return 7

    counts = {}
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        assert _counted_checks(counts, solve) == 7
    assert counts == {"force-moduli-inexact": 1}
    assert sorted(str(w.message) for w in seen) == ["a cluster was pruned", "shear result status 'moduli-disagree': ..."]


def test_a_point_that_ran_out_of_device_memory_is_tried_again(tmp_path, monkeypatch):
    """Workers sharing one GPU can exhaust it for a moment: such a point is retried in the worker after the
    realisation's factors are freed (same answer as a clean run); one that keeps failing is recorded as
    failed with the device's message, and other errors are never retried."""
    import warpfibre.run as run

    scene = tiny_scene(tmp_path, realisations=1, angles=[0.0, 45.0])
    clean = run_scene(scene, tmp_path / "clean.zarr", progress=False)
    monkeypatch.setattr(run, "DEVICE_MEMORY_WAIT", 0.0)
    real_point, calls = run._point, {"n": 0}

    def flaky(scene_, point, cache):
        calls["n"] += 1
        if point == 1 and calls["n"] <= 2:  # the composite at 45°: fails once, then is solved
            raise RuntimeError("Failed to allocate 56363328 bytes on device 'cuda:0'")
        return real_point(scene_, point, cache)

    monkeypatch.setattr(run, "_point", flaky)
    s = run_scene(scene, tmp_path / "flaky.zarr", progress=False)
    assert (s.done, s.failed, s.device_memory_retries) == (clean.done, 0, 1)
    assert "tried again after the device ran out of memory" in str(s)
    np.testing.assert_array_equal(open_store(tmp_path / "flaky.zarr").dataset()["dH_over_H0"].values,
                                  open_store(tmp_path / "clean.zarr").dataset()["dH_over_H0"].values)

    def always(scene_, point, cache):
        if point == 1:
            raise RuntimeError("cuDSSError: ALLOC_FAILED (2)")
        return real_point(scene_, point, cache)

    monkeypatch.setattr(run, "_point", always)
    s = run_scene(scene, tmp_path / "full.zarr", progress=False)
    assert s.failed == 1 and s.device_memory_retries == run.DEVICE_MEMORY_RETRIES
    assert "ALLOC_FAILED" in open_store(tmp_path / "full.zarr").reasons()[1, 0]

    def broken(scene_, point, cache):
        calls["broken"] = calls.get("broken", 0) + 1
        raise ValueError("not a memory error")

    monkeypatch.setattr(run, "_point", broken)
    s = run_scene(scene, tmp_path / "broken.zarr", progress=False)
    assert s.device_memory_retries == 0 and calls["broken"] == s.failed


def test_a_base_solve_that_ran_out_of_device_memory_is_not_remembered_as_failed(tmp_path, monkeypatch):
    """The realisation's base solve is shared by its points and its exceptions are remembered — except a
    device out-of-memory error, which is a passing condition: the retry solves the base again."""
    import warpfibre.run as run

    scene = tiny_scene(tmp_path, realisations=1, angles=[0.0, 45.0])
    clean = run_scene(scene, tmp_path / "clean.zarr", progress=False)
    monkeypatch.setattr(run, "DEVICE_MEMORY_WAIT", 0.0)
    real_solve, calls = run._solve, {"n": 0}

    def flaky(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 1:  # the first solve of the realisation is its base network's
            raise RuntimeError("cuDSSError: ALLOC_FAILED (2)")
        return real_solve(*args, **kwargs)

    monkeypatch.setattr(run, "_solve", flaky)
    s = run_scene(scene, tmp_path / "flaky.zarr", progress=False)
    assert (s.done, s.failed, s.device_memory_retries) == (clean.done, 0, 1)
    np.testing.assert_array_equal(open_store(tmp_path / "flaky.zarr").dataset()["dH_over_H0"].values,
                                  open_store(tmp_path / "clean.zarr").dataset()["dH_over_H0"].values)


def test_a_store_still_being_created_by_another_run_is_busy_not_foreign(tmp_path):
    """Between taking the lock and writing the store's fingerprint, a run's folder holds its lock and partial
    files: a second run must say the store is being written (naming the holder), not call it a foreign folder
    (the race the two-process test can hit on a loaded machine, made deterministic here)."""
    import json
    import platform

    from warpfibre.store.lock import StoreLocked

    scene = tiny_scene(tmp_path, realisations=1, angles=[0.0])
    out = tmp_path / "r.zarr"
    out.mkdir()
    (out / LOCK_NAME).write_text(json.dumps({"pid": os.getpid(), "host": platform.node(), "started": "now",
                                             "argv": [], "token": "x"}))
    (out / "zarr.json").write_text("{}")  # the first run's group, its attributes not yet written
    with pytest.raises(StoreLocked, match=f"is being written by another run \\(pid {os.getpid()} on host"):
        run_scene(scene, out, progress=False)
    assert (out / "zarr.json").read_text() == "{}" and (out / LOCK_NAME).exists()  # nothing touched


def test_a_finished_gpu_study_is_read_back_on_a_machine_without_one(tmp_path, monkeypatch):
    """A store whose scene names a CUDA device, every point finished (here solved on the CPU through the
    per-worker device variable), is resumed where no CUDA device exists: nothing to solve, no device
    needed, and the store is unchanged."""
    import warp as wp

    if wp.is_cuda_available():
        pytest.skip("the case is a machine without a CUDA device")
    scene = load_scene(tiny_scene(tmp_path, realisations=1, angles=[0.0, 45.0])).with_overrides(
        {"solver.device": "cuda:0"})
    monkeypatch.setenv("WARPFIBRE_DEVICE", "cpu")
    s = run_scene(scene, tmp_path / "r.zarr", progress=False)
    assert (s.done, s.failed) == (2, 0)
    monkeypatch.delenv("WARPFIBRE_DEVICE")
    s2 = run_scene(scene, tmp_path / "r.zarr", progress=False)
    assert (s2.done, s2.skipped, s2.device) == (0, 2, "none (nothing to solve)")
    assert open_store(tmp_path / "r.zarr").attrs["device"] == "cpu"  # the device that solved the points
    with pytest.raises(InputError, match="no CUDA device"):  # more work does need the device
        run_scene(scene.with_overrides({"ensemble.realisations": 2}), tmp_path / "r.zarr", progress=False)


def test_sweep_values_that_differ_in_their_last_bits_are_the_same_points(tmp_path):
    """A sweep value computed on another machine (NumPy's geomspace differs in the last bit between
    versions: 1e-05 or 9.999999999999999e-06) names the same point: the store resumes, nothing is lost
    or solved again."""
    first = run_scene(tiny_scene(tmp_path, realisations=1, angles=[0.0, 30.000000000000004]), tmp_path / "r.zarr",
                      progress=False)
    assert first.done == 2
    again = run_scene(tiny_scene(tmp_path, realisations=1, angles=[0.0, 30.0], name="b.toml"), tmp_path / "r.zarr",
                      progress=False)
    assert (again.done, again.skipped) == (0, 2)


def test_a_study_resumes_on_another_device(tmp_path, monkeypatch):
    """solver.device is where points are solved, not what they are: a store begun "on cuda:0" (solved here
    on the CPU through the per-worker device variable) is finished by a run of the same scene on the CPU,
    and so is a store that recorded the device in its fingerprint (as stores did before)."""
    import hashlib
    import json

    scene = load_scene(tiny_scene(tmp_path, realisations=2, angles=[0.0, 45.0]))
    gpu = scene.with_overrides({"solver.device": "cuda:0", "ensemble.realisations": 1})
    monkeypatch.setenv("WARPFIBRE_DEVICE", "cpu")
    assert run_scene(gpu, tmp_path / "r.zarr", progress=False).done == 2
    monkeypatch.delenv("WARPFIBRE_DEVICE")
    s = run_scene(scene, tmp_path / "r.zarr", progress=False)  # the CPU finishes it: one more realisation
    assert (s.done, s.skipped) == (2, 2)

    def old_digest(sc, drop_realisations=False):  # the fingerprints as they were, the device included
        d = sc.as_dict()
        d.pop("name", None)
        d.pop("description", None)
        if drop_realisations:
            d["ensemble"].pop("realisations", None)
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()

    monkeypatch.setenv("WARPFIBRE_DEVICE", "cpu")
    assert run_scene(gpu, tmp_path / "old.zarr", progress=False).done == 2
    monkeypatch.delenv("WARPFIBRE_DEVICE")
    meta = tmp_path / "old.zarr" / "zarr.json"
    doc = json.loads(meta.read_text())
    doc["attributes"].update(scene_fingerprint=old_digest(gpu), ensemble_fingerprint=old_digest(gpu, True))
    meta.write_text(json.dumps(doc))
    s = run_scene(scene, tmp_path / "old.zarr", progress=False)
    assert (s.done, s.skipped) == (2, 2)
    assert_same_results(tmp_path / "r.zarr", tmp_path / "old.zarr")


def test_a_store_fingerprinted_with_its_device_is_the_same_scene(tmp_path):
    """A store that holds the fingerprint of before (the device included) is the same scene: it resumes with
    nothing to solve, takes the current fingerprint, and gains no revision."""
    import hashlib
    import json

    scene = load_scene(tiny_scene(tmp_path, realisations=1, angles=[0.0, 45.0]))
    assert run_scene(scene, tmp_path / "r.zarr", progress=False).done == 2
    meta = tmp_path / "r.zarr" / "zarr.json"
    doc = json.loads(meta.read_text())
    old = scene.fingerprint_of_earlier_stores
    d = scene.as_dict()
    d.pop("name", None)
    d.pop("description", None)
    d["ensemble"].pop("realisations", None)
    assert scene.ensemble_fingerprint_of_earlier_stores == hashlib.sha256(
        json.dumps(d, sort_keys=True).encode()).hexdigest()
    assert old != scene.fingerprint
    doc["attributes"].update(scene_fingerprint=old, ensemble_fingerprint=scene.ensemble_fingerprint_of_earlier_stores)
    meta.write_text(json.dumps(doc))
    revisions = len(open_store(tmp_path / "r.zarr").attrs["revisions"])
    s = run_scene(scene, tmp_path / "r.zarr", progress=False)
    assert (s.done, s.skipped) == (0, 2)
    attrs = open_store(tmp_path / "r.zarr").attrs
    assert attrs["scene_fingerprint"] == scene.fingerprint
    assert attrs["ensemble_fingerprint"] == scene.ensemble_fingerprint
    assert len(attrs["revisions"]) == revisions
