import json
import os
import zipfile

import numpy as np
import pytest

from warpfibre.errors import InputError
from warpfibre.geometry import insert_inclusion, load_network, mikado, save_network, voronoi


def _assert_same(a, b):
    for f in ("nodes", "segments", "image", "family", "fibre", "wall"):
        x, y = getattr(a, f), getattr(b, f)
        assert x.dtype == y.dtype and x.shape == y.shape
        np.testing.assert_array_equal(x, y)
    for f in ("mu", "kappa"):
        x, y = getattr(a, f), getattr(b, f)
        assert (x is None) == (y is None)
        if x is not None:
            np.testing.assert_array_equal(x, y)
    assert a.width == b.width and a.height == b.height
    assert tuple(a.periodic) == tuple(b.periodic) and a.kind == b.kind


@pytest.mark.parametrize(
    "maker",
    [
        lambda: voronoi(100, 2.0, seed=1),
        lambda: insert_inclusion(mikado(200, 1.0, 4.0, seed=1), 1.5, 0.3, 10.0, 20.0).cut_walls(),
    ],
)
def test_round_trip(tmp_path, maker):
    net = maker()
    p = tmp_path / "net.npz"
    save_network(p, net)
    back = load_network(p)
    _assert_same(net, back)
    assert json.dumps(back.meta)  # plain JSON
    assert back.meta.get("seed") == net.meta.get("seed")
    assert sorted(os.listdir(tmp_path)) == ["net.npz"]


def _write(path, **arrays):
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)


def _good_arrays(net):
    save_network_bytes = {}
    header = {
        "format": "warpfibre.network",
        "version": 1,
        "width": net.width,
        "height": net.height,
        "periodic": list(net.periodic),
        "kind": net.kind,
        "has_mu": False,
        "has_kappa": False,
        "meta": {},
    }
    save_network_bytes.update(
        header=np.array(json.dumps(header)),
        nodes=net.nodes,
        segments=net.segments,
        image=net.image,
        family=net.family,
        fibre=net.fibre,
        wall=net.wall,
    )
    return save_network_bytes, header


def _hostile_cases():
    net = voronoi(30, 1.0, seed=2)
    base, header = _good_arrays(net)

    def with_(**kw):
        d = dict(base)
        d.update(kw)
        return d

    def hdr(**kw):
        h = dict(header)
        h.update(kw)
        return np.array(json.dumps(h))

    nan_nodes = net.nodes.copy()
    nan_nodes[3, 0] = np.nan
    no_nodes = dict(base)
    del no_nodes["nodes"]
    return [
        (with_(nodes=np.array([object()] * 4, dtype=object)), "nodes"),
        (with_(nodes=nan_nodes), "nodes"),
        (with_(nodes=net.nodes[:, :1].copy()), "nodes"),
        (with_(nodes=net.nodes.astype(np.float32)), "nodes"),
        (with_(segments=net.segments[:-1] + 10**6), "segments"),
        (with_(segments=net.segments.astype(np.float64)), "segments"),
        (with_(image=net.image[:-1]), "image"),
        (with_(wall=np.full(net.n_nodes, 7, np.int8)), "wall"),
        (no_nodes, "nodes"),
        (with_(header=hdr(version=99)), "version"),
        (with_(header=hdr(format="something")), "format"),
        (with_(header=hdr(width=-1.0)), "width"),
        (with_(header=hdr(periodic=[1, 0])), "periodic"),
        (with_(header=np.array("{not json")), "header"),
        (with_(header=np.array([1, 2, 3])), "header"),
        (with_(header=hdr(has_mu=True)), "mu"),
    ]


@pytest.mark.parametrize("arrays,field", _hostile_cases())
def test_hostile_files(tmp_path, arrays, field):
    p = tmp_path / "bad.npz"
    _write(p, **arrays)
    with pytest.raises(InputError, match=field):
        load_network(p)


def test_truncated_and_garbage(tmp_path):
    net = mikado(200, 1.0, 4.0, seed=4)
    p = tmp_path / "n.npz"
    save_network(p, net)
    data = p.read_bytes()
    for cut in (10, len(data) // 3, len(data) - 30):
        q = tmp_path / f"t{cut}.npz"
        q.write_bytes(data[:cut])
        with pytest.raises(InputError):
            load_network(q)
    g = tmp_path / "g.npz"
    g.write_bytes(b"\x00garbage" * 100)
    with pytest.raises(InputError, match="path"):
        load_network(g)
    with pytest.raises(InputError, match="path"):
        load_network(tmp_path / "missing.npz")
    # a corrupted member (bit flip inside the zip) is caught too
    z = bytearray(data)
    with zipfile.ZipFile(p) as zf:
        info = zf.getinfo("nodes.npy")
    z[info.header_offset + 200] ^= 0xFF
    c = tmp_path / "c.npz"
    c.write_bytes(bytes(z))
    with pytest.raises(InputError):
        load_network(c)


def test_atomic_write_leaves_nothing_on_crash(tmp_path, monkeypatch):
    net = voronoi(50, 1.0, seed=0)
    p = tmp_path / "n.npz"
    save_network(p, net)
    before = p.read_bytes()

    def boom(fh, **arrays):
        fh.write(b"PK partial")
        raise RuntimeError("simulated crash")

    monkeypatch.setattr(np, "savez", boom)
    with pytest.raises(RuntimeError):
        save_network(p, voronoi(60, 1.0, seed=1))
    assert sorted(os.listdir(tmp_path)) == ["n.npz"]
    assert p.read_bytes() == before
    q = tmp_path / "new.npz"
    with pytest.raises(RuntimeError):
        save_network(q, net)
    assert not q.exists() and sorted(os.listdir(tmp_path)) == ["n.npz"]


def test_meta_not_serialisable(tmp_path):
    net = voronoi(30, 1.0, seed=0)
    net = net.replace(meta={"bad": object()})
    with pytest.raises(InputError, match="meta"):
        save_network(tmp_path / "x.npz", net)
    assert os.listdir(tmp_path) == []
