"""fieldsdk.plots and ``fieldsdk plot``: figures are drawn from the right numbers, and saved atomically."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

pytest.importorskip("mplsoccer", reason="plots need the plot extra (mplsoccer)")

from fieldsdk import InputError, Pipeline, plots  # noqa: E402
from fieldsdk.cli import cli  # noqa: E402
from fieldsdk.io.outputs import attach_ground_truth  # noqa: E402
from fieldsdk.result import read_result  # noqa: E402
from fieldsdk.io.videojson import write_video_json  # noqa: E402
from fieldsdk.core.joints import BONES, root_of  # noqa: E402
from fieldsdk.synth.toy import template_skeleton, toy_sequence  # noqa: E402


@pytest.fixture(scope="module")
def seq():
    return toy_sequence(frames=20, players=4, seed=3)


@pytest.fixture(scope="module")
def result(seq):
    return Pipeline(initializer="ray-ground").run(seq)


def _png_ok(path) -> None:
    img = cv2.imread(str(path))
    assert img is not None and img.shape[0] > 100 and img.shape[1] > 100
    assert img.std() > 5  # not a blank canvas


def test_positions_are_roots_in_pitch_coordinates(result, tmp_path):
    fig = plots.plot_positions(result, frame=7)
    ax = fig.axes[0]
    want = root_of(result.joints_world[7].astype(float))[:, :2] + [52.5, 34.0]
    offsets = [c.get_offsets() for c in ax.collections if len(c.get_offsets()) == len(want)]
    assert any(np.allclose(np.asarray(o), want, atol=1e-4) for o in offsets)
    _png_ok(plots.save_figure(fig, tmp_path / "top.png"))


def _legends(ax):
    from matplotlib.legend import Legend

    return [a for a in ax.get_children() if isinstance(a, Legend)]


def test_a_valid_player_without_a_hip_is_still_drawn(result):
    """The pictures place a player as Result.root_world does: MidHip where the pose misses a hip."""
    from fieldsdk.core.joints import R_HIP

    j = np.array(result.joints_world)
    p = int(np.flatnonzero(result.valid[7])[0])
    j[7, p, R_HIP] = np.nan
    hipless = result.model_copy(update={"joints_world": j})
    want = hipless.root_world[7][:, :2] + [52.5, 34.0]
    assert np.isfinite(want[p]).all()
    ax = plots.plot_positions(hipless, frame=7).axes[0]
    offsets = [np.asarray(c.get_offsets()) for c in ax.collections if len(c.get_offsets()) == result.valid[7].sum()]
    assert any(np.allclose(o, want[result.valid[7]], atol=1e-4) for o in offsets)
    fig = plots.plot_heatmap(hipless, bins=(10, 7))
    mesh = next(c for c in fig.axes[0].collections if hasattr(c, "get_array") and c.get_array() is not None
                and np.ma.count(c.get_array()) > 0)
    assert float(np.nansum(np.ma.filled(mesh.get_array().astype(float), np.nan))) == \
        pytest.approx(result.valid.sum() / result.fps)


def test_trajectories_follow_every_valid_root(result, tmp_path):
    fig = plots.plot_trajectories(result, frames=(2, 15))
    lines = [ln.get_xydata() for ln in fig.axes[0].lines if len(ln.get_xydata()) == 13]
    want = root_of(result.joints_world[2:15].astype(float))[..., :2] + [52.5, 34.0]
    for p in range(want.shape[1]):
        assert any(np.allclose(ln, want[:, p], atol=1e-4) for ln in lines)
    _png_ok(plots.save_figure(fig, tmp_path / "traj.png"))


def test_heatmap_counts_player_seconds(result, tmp_path):
    fig = plots.plot_heatmap(result, bins=(10, 7))
    mesh = next(c for c in fig.axes[0].collections if hasattr(c, "get_array") and c.get_array() is not None
                and np.ma.count(c.get_array()) > 0)
    total = float(np.nansum(np.ma.filled(mesh.get_array().astype(float), np.nan)))
    assert total == pytest.approx(result.valid.sum() / result.fps)
    _png_ok(plots.save_figure(fig, tmp_path / "heat.png"))


def test_heatmap_of_one_player(result):
    fig = plots.plot_heatmap(result, players=[1])
    assert "player-frames" in fig.axes[0].get_title()
    assert f"({int(result.valid[:, 1].sum())} player-frames" in fig.axes[0].get_title()


def test_skeleton_3d_draws_every_bone(result, tmp_path):
    fig = plots.plot_skeleton_3d(result, frame=4, players=[0, 2])
    ax = fig.axes[0]
    # pitch markings + one bone polyline per player + one dashed ground-truth polyline per player
    bone_lines = [ln for ln in ax.lines if len(ln.get_data_3d()[0]) == 3 * len(BONES)]
    assert len(bone_lines) == 4
    xs, ys, zs = bone_lines[0].get_data_3d()
    seg = np.stack((xs, ys, zs), -1)[0::3]                       # the child end of each bone
    assert np.allclose(seg, result.joints_world[4, 0, [c for c, _ in BONES]], atol=1e-5)
    assert ax.get_zlim()[0] == 0
    _png_ok(plots.save_figure(fig, tmp_path / "sk.png"))


def test_project_points_matches_opencv(seq):
    c = seq.cameras
    pts = plots.marking_points_3d(step=2.0)
    pts = pts[np.isfinite(pts).all(-1)]
    uv = plots.drawable_pixels(pts, c.K[0], c.R[0], c.t[0], c.dist[0], c.image_size)
    ref, _ = cv2.projectPoints(pts, cv2.Rodrigues(c.R[0])[0], c.t[0], c.K[0],
                               np.array([*c.dist[0], 0, 0, 0]))
    ref = ref[:, 0]
    ok = np.isfinite(uv).all(-1)
    assert ok.sum() > 50
    assert np.abs(uv[ok] - ref[ok]).max() < 1e-6


def test_project_points_drops_points_behind_or_far_outside(seq):
    c = seq.cameras
    centre = c.centers[0]
    behind = centre - 10 * c.forward[0]
    far_side = centre + 100 * np.cross(c.forward[0], [0, 0, 1.0])     # 90 degrees off axis
    uv = plots.drawable_pixels(np.stack((behind, far_side)), c.K[0], c.R[0], c.t[0], c.dist[0], c.image_size)
    assert np.isnan(uv).all()


def test_overlay_puts_projected_skeletons_on_keypoints(seq, result, tmp_path):
    fig = plots.plot_overlay(seq, frame=3, result=result)
    ax = fig.axes[0]
    assert ax.get_xlim() == (0, 1920) and ax.get_ylim() == (1080, 0)
    # the estimate's skeleton lines, reprojected, land on the observed (noise-free) keypoints
    sk = [ln for ln in ax.lines if len(ln.get_xydata()) == 3 * len(BONES) and ln.get_linestyle() == "-"]
    assert len(sk) == seq.num_players
    kp = seq.observations.keypoints_2d[3, 0, [c for c, _ in BONES]]
    assert np.allclose(sk[0].get_xydata()[0::3], kp, atol=1e-3)
    _png_ok(plots.save_figure(fig, tmp_path / "ov.png"))


def test_overlay_on_a_given_image_and_wrong_sizes(seq, result, tmp_path):
    img = np.full((1080, 1920, 3), 90, np.uint8)
    cv2.imwrite(str(tmp_path / "frame.png"), img)
    fig = plots.plot_overlay(seq, 0, image=tmp_path / "frame.png")
    assert fig.axes[0].images
    with pytest.raises(InputError, match="image is 20x10, the camera's image size is 1920x1080"):
        plots.plot_overlay(seq, 0, image=np.zeros((10, 20, 3)))
    assert plots.plot_overlay(seq, 0, image=np.zeros((1080, 1920))).axes[0].images      # grey frames too
    other = Pipeline().run(toy_sequence(frames=5, players=4))
    with pytest.raises(InputError, match="not a result of this sequence"):
        plots.plot_overlay(seq, 0, result=other)


def test_facing_follows_heading():
    for heading in (0.0, 1.0, -2.5):
        j = template_skeleton(np.array([3.0, -4.0]), heading)
        assert np.allclose(plots.facing(j), [np.cos(heading), np.sin(heading)], atol=1e-9)


def test_pitch_markings_follow_fieldsdk_pitch():
    from fieldsdk.core import pitch

    lines = plots.marking_polylines_3d(step=0.5)
    coarse = pitch.pitch_polylines()
    assert len(lines) == len(coarse)
    for dense, p in zip(lines, coarse):
        assert (dense[:, 2] == 0).all()
        assert np.linalg.norm(np.diff(dense, axis=0), axis=1).max() <= 0.5 + 1e-9
        # same ends, every vertex of the model kept, and the path length unchanged
        assert np.allclose(dense[[0, -1], :2], p[[0, -1]])
        assert all(np.linalg.norm(dense[:, :2] - v, axis=1).min() < 1e-12 for v in p)
        assert np.linalg.norm(np.diff(dense, axis=0), axis=1).sum() == pytest.approx(
            np.linalg.norm(np.diff(p, axis=0), axis=1).sum())
    outline = lines[0]
    assert outline[:, 0].max() == pytest.approx(52.45) and outline[:, 1].max() == pytest.approx(33.95)


def test_sequence_without_ground_truth_is_a_clear_error(seq):
    bare = seq.model_copy(update={"joints_world_gt": None})
    with pytest.raises(InputError, match="no world joints"):
        plots.plot_positions(bare)
    with pytest.raises(InputError, match="out of range"):
        plots.plot_positions(seq, frame=20)
    with pytest.raises(InputError, match="expected a fieldsdk Result or Sequence"):
        plots.plot_trajectories(np.zeros(3))


def test_save_figure_is_atomic(result, tmp_path, monkeypatch):
    fig = plots.plot_positions(result)
    target = tmp_path / "fig.png"
    target.write_bytes(b"old")

    def boom(*a, **k):
        raise RuntimeError("disk full")

    monkeypatch.setattr(fig, "savefig", boom)
    with pytest.raises(RuntimeError):
        plots.save_figure(fig, target)
    assert target.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["fig.png"]
    with pytest.raises(InputError, match="unknown figure format"):
        plots.save_figure(fig, tmp_path / "fig.gif")


def test_attach_ground_truth_checks_the_pair(result, seq):
    bare = result.model_copy(update={"joints_world_gt": None})
    back = attach_ground_truth(bare, seq)
    assert back.joints_world_gt is seq.joints_world_gt
    with pytest.raises(InputError, match="do not belong together"):
        attach_ground_truth(bare, toy_sequence(frames=5, players=4))
    ids = list(seq.player_ids or [f"p{i}" for i in range(seq.num_players)])
    swapped = bare.model_copy(update={"player_ids": [ids[1], ids[0], *ids[2:]]})
    with pytest.raises(InputError, match=f"track 0 is player '{ids[1]}' in the result, '{ids[0]}' in sequence"):
        attach_ground_truth(swapped, seq.model_copy(update={"player_ids": ids}))
    # another clip of the same shape and name (another seed): its players are in the picture elsewhere
    o = seq.observations
    boxes = np.array(o.boxes)
    boxes[3, 1] = np.nan
    moved = seq.model_copy(update={"observations": o.model_copy(update={"boxes": boxes})})
    with pytest.raises(InputError, match="disagree on which players are in the picture in 1 player-frames "
                                         r"\(the first: frame 3, track 1: answered in the result, no box"):
        attach_ground_truth(bare, moved)
    with pytest.raises(InputError, match="the result was made at .* fps, the clip is read at 12.5 fps"):
        attach_ground_truth(bare, seq.model_copy(update={"fps": 12.5}))
    # another clip of the same shape (and no player ids to tell): the names decide
    other = seq.model_copy(update={"name": "another-clip", "player_ids": None})
    with pytest.raises(InputError, match=f"the result is of sequence '{bare.sequence}', the clip .*holds 'another-clip'"):
        attach_ground_truth(bare.model_copy(update={"player_ids": None}), other)


@pytest.fixture(scope="module")
def files(tmp_path_factory, seq, result):
    d = tmp_path_factory.mktemp("plotcli")
    return write_video_json(seq, d / "clip.video.json"), result.save(d / "poses.npz"), d


@pytest.mark.parametrize("kind", ["top", "trajectories", "heatmap", "skeleton3d", "overlay"])
def test_cli_plot_every_kind(files, kind):
    video, poses, d = files
    out = d / f"{kind}.png"
    at = ["--frames", "1:4"] if kind in ("trajectories", "heatmap") else ["--frame", "2"]
    r = CliRunner().invoke(cli, ["plot", str(poses), "--video", str(video), "--kind", kind, *at,
                                 "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert f"wrote {out}" in r.output
    _png_ok(out)


def test_cli_plot_clip_and_errors(files):
    video, poses, d = files
    run = CliRunner().invoke
    r = run(cli, ["plot", str(video), "-k", "trajectories", "--frames", "0:10", "-o", str(d / "c.png")])
    assert r.exit_code == 0, r.output
    r = run(cli, ["plot", str(poses), "-k", "overlay", "-o", str(d / "x.png")])
    assert r.exit_code == 1 and "pass --video" in r.output and "Traceback" not in r.output
    as_json = read_result(poses).save(d / "poses.json")          # a JSON result plots as its .npz does
    r = run(cli, ["plot", str(as_json), "-k", "top", "--video", str(video), "-o", str(d / "j.png")])
    assert r.exit_code == 0, r.output
    r = run(cli, ["plot", str(poses), "-f", "99", "-o", str(d / "x.png")])
    assert r.exit_code == 1 and "frame 99 is out of range" in r.output
    r = run(cli, ["plot", str(poses), "-k", "heatmap", "--frames", "a:b", "-o", str(d / "x.png")])
    assert r.exit_code == 2 and "START:STOP" in r.output
    assert not (d / "x.png").exists()


def test_cli_plot_teams(files, seq):
    video, poses, d = files
    run = CliRunner().invoke
    (d / "teams.json").write_text('{"p0": "home", "p1": "home", "p2": "away"}')
    r = run(cli, ["plot", str(poses), "-k", "top", "--teams", str(d / "teams.json"), "-o", str(d / "t.png")])
    assert r.exit_code == 0, r.output
    (d / "bad.json").write_text('{"nobody": "home"}')
    r = run(cli, ["plot", str(poses), "--teams", str(d / "bad.json"), "-o", str(d / "t2.png")])
    assert r.exit_code == 1 and "ids not in the result: nobody" in r.output
    (d / "list.json").write_text('["home"]')
    r = run(cli, ["plot", str(poses), "--teams", str(d / "list.json"), "-o", str(d / "t2.png")])
    assert r.exit_code == 1 and "expected a JSON object" in r.output


def test_team_colours(result):
    from fieldsdk.plots._common import TEAM_COLOURS, player_colours

    assert player_colours(4, ["home", "away", "home", "other"]) == \
        [TEAM_COLOURS[0], TEAM_COLOURS[1], TEAM_COLOURS[0], TEAM_COLOURS[2]]
    # a team keeps its colour whoever comes first (another clip, another track order)
    assert player_colours(3, ["away", "other", "home"]) == [TEAM_COLOURS[1], TEAM_COLOURS[2], TEAM_COLOURS[0]]
    assert player_colours(2, ["zebras", "lions"]) == [TEAM_COLOURS[4], TEAM_COLOURS[3]]
    teams = ["away"] + ["home"] * (result.valid.shape[1] - 1)
    for fig in (plots.plot_positions(result, frame=3, teams=teams), plots.plot_trajectories(result, teams=teams)):
        texts = [t.get_text() for leg in _legends(fig.axes[0]) for t in leg.get_texts()]
        assert "team: home" in texts and "team: away" in texts, texts
    with pytest.raises(InputError, match="3 team labels for 4 players"):
        plots.plot_positions(result, teams=["a", "b", "c"])


# -- readable pictures ---------------------------------------------------------------------------
def test_busiest_group_by_hand():
    roots = np.array([[0, 0, 0.9], [3, 0, 0.9], [0, 4, 0.9], [40, 0, 0.9], [41, 1, 0.9], [np.nan] * 3])
    np.testing.assert_array_equal(plots.busiest_group(roots, radius=8.0), [0, 1, 2])
    np.testing.assert_array_equal(plots.busiest_group(roots, radius=8.0, around=4), [3, 4])
    with pytest.raises(InputError, match="not valid"):
        plots.busiest_group(roots, around=5)


def test_skeleton_3d_zooms_to_a_group_by_default(result):
    roots = np.where(result.valid[4][:, None], root_of(result.joints_world[4].astype(float)), np.nan)
    want = plots.busiest_group(roots)
    ax = plots.plot_skeleton_3d(result, frame=4, ground_truth=False).axes[0]
    assert len([ln for ln in ax.lines if len(ln.get_data_3d()[0]) == 3 * len(BONES)]) == len(want)
    lo, hi = ax.get_xlim()
    assert hi - lo <= np.ptp(roots[want, 0]) + 2 * 3.0 + 1.0        # the group's extent plus the margin
    every = plots.plot_skeleton_3d(result, frame=4, whole_pitch=True, ground_truth=False).axes[0]
    assert len([ln for ln in every.lines if len(ln.get_data_3d()[0]) == 3 * len(BONES)]) == int(result.valid[4].sum())


def test_overlay_keeps_players_cut_by_the_top_edge_whole(seq, result):
    o = seq.observations
    f = 3
    v_top = np.nanmin(o.boxes[f, :, 1])
    shift = v_top + 40.0                          # move the picture up: the top player's head leaves the image
    c = seq.cameras
    K = c.K.copy()
    K[:, 1, 2] -= shift
    moved = seq.model_copy(update={"cameras": c.model_copy(update={"K": K})})
    fig = plots.plot_overlay(moved, f, result=Pipeline().run(moved), boxes=False, keypoints=False)
    v_lo = fig.axes[0].get_ylim()[1]
    assert v_lo < -30                            # the view grew above the image's top row
    plain = plots.plot_overlay(seq, f, result=result)
    assert plain.axes[0].get_ylim() == (1080.0, 0.0)   # nothing beyond the edges: the image itself


def test_top_view_legend_explains_rings_lines_and_arrows(seq, result):
    with_gt = attach_ground_truth(result, seq)
    labels = [t.get_text() for t in plots.plot_positions(with_gt, 5).axes[0].get_legend().get_texts()]
    assert any("hollow ring" in t for t in labels) and any("error" in t for t in labels)
    assert any(t.startswith("facing") for t in labels) and any("estimate" in t for t in labels)


def test_quicklook_writes_top_view_and_overlay(seq, result, tmp_path):
    paths = plots.quicklook(seq, result, tmp_path, prefix="x_")
    assert [p.name for p in paths] == ["x_top.png", "x_overlay.png"]
    for p in paths:
        _png_ok(p)
    assert plots.busiest_frame(result) == int(np.argmax(result.valid.sum(1)))
