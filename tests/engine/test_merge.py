"""The FeetSLAM merge of finished maps (app/engine/merge.py): four maps of one office in four frames
merge with their relative transforms within 1 m and 3 deg of the truth, a map of another building is
left out with its reason, and a base map keeps its frame."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.engine import entropy, merge
from app.engine import transition_map as tm
from app.engine.transition_map import TransitionMap
from app.engine.turbo.model import Transform, wrap_rad
from tests.engine.test_alignment import _corridor, _corridor_walk, _in_frame, _office, _office_walk

#: each map's frame in the building: (rotation of its x axis, rad; its origin, m)
FRAMES = [(0.0, (0.0, 0.0)), (0.7, (10.0, 0.0)), (-1.2, (20.0, 16.0)), (2.5, (40.0, 8.0))]


def office_maps(seed: int = 0) -> list[TransitionMap]:
    """Four maps of office ``seed``, each of two laps, each in the frame of FRAMES."""
    b = _office(seed)
    out = []
    for k, (rot, start) in enumerate(FRAMES):
        xy = np.concatenate([_office_walk(b, np.random.default_rng(100 * k + j)) for j in range(2)])
        out.append(TransitionMap.from_path(_in_frame(xy, rot, start)))
    return out


def truth(k: int) -> Transform:
    """Map k's frame into the building frame."""
    rot, (x, y) = FRAMES[k]
    return Transform(rot, x, y)


def transform_errors(found: Transform, true: Transform, tmap: TransitionMap) -> tuple[float, float]:
    """(rotation error deg, mean position error m over the map's hexagon centres) of a transform."""
    from app.engine.hexgrid import hex_to_point

    x, y = hex_to_point(tmap.qr[:, 0], tmap.qr[:, 1], tmap.hex_radius_m)
    pts = np.stack([x, y], 1)
    d = found.apply_points(pts) - true.apply_points(pts)
    rot = abs(math.degrees(float(wrap_rad(found.rotation_rad - true.rotation_rad))))
    return rot, float(np.hypot(d[:, 0], d[:, 1]).mean())


@pytest.fixture(scope="module")
def maps():
    return office_maps()


@pytest.fixture(scope="module")
def merged(maps):
    return merge.merge_maps([merge.Contribution(m) for m in maps])


def test_four_maps_merge_within_1_m_and_3_deg_of_the_truth(maps, merged):
    assert sorted(merged.order) == [0, 1, 2, 3]
    founder = merged.order[0]
    assert merged.order[0] == merge.entropy_order(maps)[0]  # the lowest map entropy founds the merge
    assert merged.outcomes[founder].transform == Transform()
    # the merge's frame is the founder's: map k's truth into it is founder^-1 after k
    for k, out in enumerate(merged.outcomes):
        assert out.merged and out.reason is None
        true = truth(founder).inverse().compose(truth(k))
        rot_err, pos_err = transform_errors(out.transform, true, maps[k])
        assert rot_err < 3.0 and pos_err < 1.0, (k, rot_err, pos_err)
    # the merged map is exactly the maps moved by their transforms and summed
    expected = tm.sum_maps([merged.outcomes[k].transform.apply_map(maps[k]) for k in merged.order])
    assert merged.merged.equals(expected)
    assert merged.merged.total_crossings() == pytest.approx(sum(m.total_crossings() for m in maps))
    # a merge of four laps-pairs has a lower map entropy (eq. 26) than any one of them
    assert float(entropy.map_entropy(merged.merged)) < min(float(entropy.map_entropy(m)) for m in maps)


def test_a_map_of_another_building_is_not_merged_and_says_why(maps, merged):
    corridor = TransitionMap.from_path(_corridor_walk(_corridor(3), np.random.default_rng(5)))
    out = merge.merge_maps([merge.Contribution(corridor)], base=merged.merged, base_contributions=4)
    assert not out.outcomes[0].merged and out.order == []
    assert "shares no area" in out.outcomes[0].reason
    assert out.outcomes[0].per_shared_hex_bits > merge.MergeParams().max_shared_relative_entropy_bits
    assert out.merged.equals(merged.merged)  # the base is unchanged
    # where its best alignment would have put it: that alignment's overlap is the one reported
    best = out.outcomes[0].best_transform
    assert best is not None
    moved = best.apply_map(corridor)
    assert int(np.isin(moved.keys, merged.merged.keys).sum()) == out.outcomes[0].shared_hexes


def test_joining_a_base_keeps_its_frame_and_a_path_aligns_the_walk(maps):
    base = maps[0]
    b = _office(0)
    xy = _office_walk(b, np.random.default_rng(77))
    own = _in_frame(xy, 0.7, (10.0, 0.0))  # the walk in frame 1, its map and its path
    walk_map = TransitionMap.from_path(own)
    out = merge.merge_maps([merge.Contribution(walk_map, own)], base=base, base_contributions=1)
    (joined,) = out.outcomes
    assert joined.merged and out.order == [0] and joined.best_transform == joined.transform
    rot_err, pos_err = transform_errors(joined.transform, truth(1), walk_map)  # frame 0 is the building's
    assert rot_err < 3.0 and pos_err < 1.0, (rot_err, pos_err)
    assert out.merged.equals(tm.sum_maps([base, joined.transform.apply_map(walk_map)]))


def test_empty_maps_are_left_out_and_params_are_checked():
    empty = TransitionMap.empty()
    out = merge.merge_maps([merge.Contribution(empty)])
    assert out.merged is None and out.outcomes[0].reason == "the map has no hexagons"
    with pytest.raises(ValueError, match="rotation_step_deg"):
        merge.MergeParams.from_dict({"rotation_step_deg": 0})


def test_reframe_moves_the_merge_into_the_anchors_frame(maps, merged):
    """A rebuild keeps the site frame: the merge re-expressed in map 0's frame has map k's transform
    within 1 m and 3 deg of truth(k) (frame 0 is the building's), each map moved once and summed."""
    out = merge.reframe([merge.Contribution(m) for m in maps], merged, 0)
    assert out.outcomes[0].transform == Transform() and out.order == merged.order
    for k, o in enumerate(out.outcomes):
        rot_err, pos_err = transform_errors(o.transform, truth(k), maps[k])
        assert rot_err < 3.0 and pos_err < 1.0, (k, rot_err, pos_err)
    expected = tm.sum_maps([out.outcomes[k].transform.apply_map(maps[k]) for k in out.order])
    assert out.merged.equals(expected)
    assert out.merged.total_crossings() == pytest.approx(merged.merged.total_crossings())


def test_the_limit_is_the_fixed_one_or_twice_the_merged_scores_median_from_three_on():
    p = merge.MergeParams()
    assert p.max_shared_relative_entropy_bits == 17.5 and p.max_shared_bits_over_median == 2.0
    assert merge.score_limit_bits(p) == 17.5
    assert merge.score_limit_bits(p, [30.0, 40.0]) == 17.5  # two scores: not yet
    assert merge.score_limit_bits(p, [10.0, 12.0, 30.0]) == pytest.approx(24.0)  # 2 x median 12
    assert merge.score_limit_bits(p, [5.0, 6.0, 7.0, 8.0]) == 17.5  # 2 x 6.5 is below the fixed one
    q = merge.MergeParams(max_shared_bits_over_median=3.0, max_shared_relative_entropy_bits=1.0)
    assert merge.score_limit_bits(q, [4.0, 2.0, 9.0, 1.0]) == pytest.approx(9.0)  # 3 x median 3


def test_a_contribution_above_the_fixed_limit_joins_a_merge_whose_scores_are_high(maps, merged):
    """The corridor of another building scores X > 17.5 against the office's merge: merged when the
    base's contributions scored X / 1.5 (limit 2 X / 1.5), left out when they scored X / 2.5."""
    corridor = merge.Contribution(
        TransitionMap.from_path(_corridor_walk(_corridor(3), np.random.default_rng(5)))
    )
    alone = merge.merge_maps([corridor], base=merged.merged, base_contributions=4)
    x = alone.outcomes[0].per_shared_hex_bits
    assert x > 17.5 and f"up to {17.5:.2f} bits" in alone.outcomes[0].reason
    high = merge.merge_maps([corridor], base=merged.merged, base_contributions=4, base_scores=[x / 1.5] * 3)
    assert high.outcomes[0].merged and high.outcomes[0].per_shared_hex_bits == pytest.approx(x)
    assert high.outcomes[0].transform == alone.outcomes[0].best_transform
    low = merge.merge_maps([corridor], base=merged.merged, base_contributions=4, base_scores=[x / 2.5] * 3)
    limit = max(17.5, 2 * x / 2.5)
    assert not low.outcomes[0].merged and f"up to {limit:.2f} bits" in low.outcomes[0].reason
    # the founder of a merge was not aligned: it has no score; the others have theirs
    founder = merged.order[0]
    assert merged.outcomes[founder].per_shared_hex_bits is None
    assert all(merged.outcomes[k].per_shared_hex_bits > 0 for k in merged.order[1:])
