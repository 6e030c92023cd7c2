import json

import numpy as np
import pytest

from warpfibre.geometry import insert_inclusion, mikado, network_stats, voronoi


def test_mikado_stats():
    net = mikado(400, 1.0, 5.0, seed=1)
    st = network_stats(net)
    lens = net.segment_lengths()
    assert st.n_nodes == net.n_nodes and st.n_segments == net.n_segments
    assert st.l_c == pytest.approx(lens.mean())
    assert st.l_c_crossings == pytest.approx(1.0 / net.meta["crossings_per_fibre"])
    assert st.crossings_per_fibre == net.meta["crossings_per_fibre"]
    assert st.line_density == pytest.approx(lens.sum() / 25.0)
    assert st.length_cv == pytest.approx(lens.std() / lens.mean())
    assert st.length_hist_counts.sum() == net.n_segments
    assert st.length_hist_edges.size == st.length_hist_counts.size + 1
    assert st.coordination_counts.sum() == net.n_nodes
    assert set(st.coordination_values.tolist()) <= {2, 3, 4}
    assert st.n_fibres <= 400
    d = st.as_dict()
    json.dumps(d)
    with pytest.raises(Exception):
        st.l_c = 1.0  # frozen
    assert net.stats().l_c == st.l_c


def test_stats_base_only_with_inclusion():
    net = voronoi(200, 1.0, seed=2)
    inc = insert_inclusion(net, 0.6, 0.5, 1.0, 1.0)
    a, b = network_stats(net), network_stats(inc)
    # l_c and line density count base segments only; inclusion splits base segments
    assert b.total_base_length == pytest.approx(a.total_base_length, rel=1e-13)
    assert b.n_base_segments == a.n_base_segments + inc.meta["inclusion"]["n_crossings"]
    assert np.isnan(a.l_c_crossings) and np.isnan(a.crossings_per_fibre)
    assert a.l_c == pytest.approx(net.segment_lengths().mean())
