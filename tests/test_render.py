"""Rendering: episode frames and GIFs, morphology pictures, and the CLI."""

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import voxtaichi
from voxtaichi import render
from voxtaichi.bodies import compile_body
from voxtaichi.morphology import H_ACT, RIGID, SOFT, V_ACT, InvalidBodyError, parse_body

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = "3,3,3/3,0,3/3,0,3"
CFG = render.FrameConfig()
SCALE = CFG.voxel_px / 0.1                      # pixels per simulation unit


def _cli(*args):
    return subprocess.run([sys.executable, str(ROOT / "cli.py"), *args], capture_output=True,
                          text=True, cwd=ROOT, timeout=300)


def _gif_frames(path):
    with Image.open(path) as im:
        frames = []
        for k in range(im.n_frames):
            im.seek(k)
            frames.append(np.asarray(im.convert("RGB")))
        return frames, im.size


def _robot_mask(frame):
    """Actuator pixels: the only saturated colours above the ground away from the goal
    (outlines excluded)."""
    f = frame.astype(int)
    mask = ((f.max(axis=2) - f.min(axis=2)) > 80) & (np.abs(f - render.EDGE).sum(axis=2) > 40)
    mask[CFG.height - CFG.ground_px - 1:] = False
    return mask


def _ground_left_edge(frame):
    row = frame[CFG.height - CFG.ground_px + CFG.voxel_px // 2].astype(int)
    dark = np.flatnonzero((np.abs(row - render.COLORS[RIGID]) <= 12).all(axis=1))
    return int(dark[0])


# ---------------------------------------------------------------------- frames
def test_frame_is_y_up_with_the_robot_on_the_ground():
    body = np.array([[V_ACT] * 3, [SOFT] * 3, [H_ACT] * 3])
    renderer = render.Renderer(body)
    frame = renderer.frame(compile_body(body, min_actuators=0).positions)
    assert frame.shape == (CFG.height, CFG.width, 3) and frame.dtype == np.uint8
    rows = {m: np.nonzero((frame == render.COLORS[m]).all(axis=2))[0] for m in (V_ACT, SOFT, H_ACT)}
    assert all(len(r) > 100 for r in rows.values())
    # row 0 of the body (vertical actuators) is drawn on top, the last row at the bottom
    assert rows[V_ACT].mean() < rows[SOFT].mean() < rows[H_ACT].mean()
    ground_top = CFG.height - CFG.ground_px
    assert abs(rows[H_ACT].max() - (ground_top - 1)) <= 1        # resting on the ground
    ground = frame[ground_top + 2:ground_top + CFG.voxel_px - 2, CFG.width // 2]
    assert (np.abs(ground.astype(int) - render.COLORS[RIGID]) <= 2).all()
    # camera centred on the robot: actuator pixels are centred horizontally
    cols = np.nonzero(_robot_mask(frame))[1]
    assert abs(cols.mean() - CFG.width / 2) < 2


def test_goal_line_is_drawn_at_x_9_9():
    renderer = render.Renderer(parse_body(REFERENCE))
    frame = renderer.frame(compile_body(parse_body(REFERENCE)).positions, camera_x=9.5)
    goal_col = int(round(CFG.width / 2 + 0.4 * SCALE))
    red = (frame[20] == render.GOAL).all(axis=1)
    assert red[goal_col - 1:goal_col + 2].any() and red.sum() <= 4


def test_rendered_gif_frames_show_the_robot_walking(tmp_path):
    body = parse_body(REFERENCE)
    ep = render.simulate_episode(body, max_env_steps=100)
    moved = float(np.mean(ep["positions"][100, :12, 0]) - np.mean(ep["positions"][0, :12, 0]))
    assert moved > 0.1                                    # the default gait walks forward
    assert ep["fitness_curve"][100] == pytest.approx(ep["fitness"], abs=1e-9)
    # camera following the robot: the robot stays centred while the world slides left
    path = render.save_animation(render.render_episode(body, ep["positions"],
                                                       ep["fitness_curve"]), tmp_path / "a.gif")
    frames, size = _gif_frames(path)
    assert size == (CFG.width, CFG.height) and len(frames) == 101
    for f in frames[::10]:
        cols = np.nonzero(_robot_mask(f))[1]
        assert len(cols) > 200 and abs(cols.mean() - CFG.width / 2) < 12
    shift = _ground_left_edge(frames[0]) - _ground_left_edge(frames[-1])
    assert shift == pytest.approx(moved * SCALE, abs=2)
    assert not np.array_equal(frames[0], frames[50])
    # fixed camera: the robot itself crosses the frame
    fixed = render.FrameConfig(follow=False)
    frames = render.render_episode(body, ep["positions"], stride=25, config=fixed)
    assert len(frames) == 5
    centre = [np.nonzero(_robot_mask(f))[1].mean() for f in frames]
    assert np.all(np.diff(centre) > 0)
    assert centre[-1] - centre[0] == pytest.approx(moved * SCALE, abs=6)


def test_episode_frames_stop_at_termination():
    from voxtaichi.morphology import bodies_from_ids, enumerate_viable
    rng = np.random.default_rng(2)                        # robot 1 goes unstable at step 34
    bodies = bodies_from_ids(rng.choice(enumerate_viable((3, 3)), 4), (3, 3))
    actions = np.where(rng.random((4, 20, 9)) < 0.5, 0.6, 1.6)
    out = voxtaichi.rollout_open_loop(bodies[1:2], actions[1:2])
    assert out["done_at"][0] == 34
    frames = render.render_episode(bodies[1], out["positions"][0], stride=10)
    assert len(frames) == 5                               # steps 0, 10, 20, 30, 34
    assert render.episode_frame_steps(34, 10).tolist() == [0, 10, 20, 30, 34]
    assert render.episode_frame_steps(30, 10).tolist() == [0, 10, 20, 30]


def test_full_episode_gif_renders_in_seconds(tmp_path):
    start = time.perf_counter()
    result = render.render_walk(parse_body(REFERENCE), tmp_path / "walk.gif", stride=2)
    elapsed = time.perf_counter() - start
    frames, size = _gif_frames(result["path"])
    assert result["env_steps"] == 500 and result["n_frames"] == len(frames) == 251
    assert size == (480, 240)
    assert elapsed < 30, f"500-step GIF took {elapsed:.1f} s"


def test_mp4_when_an_encoder_is_installed(tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    import imageio.v3 as iio
    body = parse_body(REFERENCE)
    positions = render.simulate_episode(body, max_env_steps=20)["positions"]
    frames = render.render_episode(body, positions)
    video = iio.imread(render.save_animation(frames, tmp_path / "w.mp4", fps=25))
    assert video.shape == (21, CFG.height, CFG.width, 3)


# ---------------------------------------------------------------------- morphology pictures
def test_draw_bodies_uses_the_paper_colours():
    bodies = [np.array([[RIGID, SOFT], [H_ACT, V_ACT]]), parse_body(REFERENCE)]
    cell = 20
    img = render.draw_bodies(bodies, cell_px=cell, gap_px=10)
    assert img.shape == (10 + 3 * cell + 10, 10 + 2 * (3 * cell + 10), 3)

    def centre(tile, r, c):
        x0 = 10 + tile * (3 * cell + 10)
        return tuple(img[10 + r * cell + cell // 2, x0 + c * cell + cell // 2])

    assert centre(0, 0, 0) == render.COLORS[RIGID] == (38, 38, 38)
    assert centre(0, 0, 1) == render.COLORS[SOFT]
    assert centre(0, 1, 0) == render.COLORS[H_ACT]
    assert centre(0, 1, 1) == render.COLORS[V_ACT]
    assert centre(1, 1, 1) == (255, 255, 255)                     # empty cell
    assert centre(1, 2, 2) == render.COLORS[H_ACT]
    orange, blue = np.array(render.COLORS[H_ACT]), np.array(render.COLORS[V_ACT])
    assert orange[0] > orange[1] > orange[2] and blue[2] > blue[1] > blue[0]
    labelled = render.draw_bodies(bodies, cell_px=cell, labels=["a", "b\nc"], n_cols=1)
    assert labelled.shape[0] > 2 * 3 * cell and labelled.shape[1] < img.shape[1]
    with pytest.raises(ValueError, match="labels"):
        render.draw_bodies(bodies, labels=["one"])


# ---------------------------------------------------------------------- errors
def test_bad_inputs_raise_clear_errors(tmp_path):
    with pytest.raises(InvalidBodyError, match="4-connected"):
        render.Renderer(np.array([[3, 0, 3], [0, 0, 0], [3, 3, 3]]))
    with pytest.raises(render.WeightsFileError, match="does not exist"):
        render.load_weights(tmp_path / "missing.npy", (3, 3))
    np.save(tmp_path / "short.npy", np.zeros(10))
    with pytest.raises(ValueError, match="1417"):
        render.load_weights(tmp_path / "short.npy", (3, 3))
    np.save(tmp_path / "ok.npy", np.zeros((1, 1417)))
    assert render.load_weights(tmp_path / "ok.npy", (3, 3)).shape == (1417,)
    with pytest.raises(ValueError, match=".gif or .mp4"):
        render.check_animation_path(tmp_path / "walk.avi")
    if not render.mp4_available():
        with pytest.raises(render.MissingEncoderError, match="imageio-ffmpeg"):
            render.check_animation_path(tmp_path / "walk.mp4")
    with pytest.raises(ValueError, match="positions"):
        render.render_episode(parse_body(REFERENCE), np.zeros((5, 3, 2)))


# ---------------------------------------------------------------------- CLI
def test_cli_render_and_draw(tmp_path):
    result = _cli("render", "--body", REFERENCE, "--steps", "20", "--out", str(tmp_path / "w.gif"))
    assert result.returncode == 0, result.stderr
    assert "11 frames" in result.stdout and "fitness" in result.stdout
    frames, size = _gif_frames(tmp_path / "w.gif")
    assert len(frames) == 11 and size == (480, 240)
    result = _cli("draw", "--body", REFERENCE, "--body", "1,2,4/4,0,0/4,4,4", "--ids", "93,4193",
                  "--out", str(tmp_path / "b.png"), "--cell-px", "10")
    assert result.returncode == 0, result.stderr
    img = np.asarray(Image.open(tmp_path / "b.png").convert("RGB"))
    assert img.shape[1] == 10 + 4 * (30 + 10)
    assert (img == render.COLORS[V_ACT]).all(axis=2).any()


def _write_landscape(directory, ids, weights=None):
    from evo.landscape.records import chunk_name, landscape_table, write_table_atomic
    directory.mkdir()
    n = len(ids)
    table = landscape_table(morphology_ids=ids, grid="3x3", n_active=[3] * n, n_passive=[0] * n,
                            best_fitness=np.arange(n, dtype=float),
                            fitness_per_generation=np.zeros((n, 2)), seed=0,
                            best_weights=weights)
    write_table_atomic(table, directory / chunk_name(0, n))


def test_cli_render_landscape_controller(tmp_path):
    from voxtaichi.morphology import body_from_id, morphology_id
    ids = sorted(morphology_id(parse_body(text)) for text in (REFERENCE, "1,2,4/4,0,0/4,4,4"))
    weights = np.random.default_rng(0).normal(0, 0.5, (2, 1417))
    _write_landscape(tmp_path / "with", ids, weights)
    _write_landscape(tmp_path / "without", ids)
    result = _cli("render", "--landscape", str(tmp_path / "with"), "--morphology", str(ids[1]),
                  "--steps", "30", "--out", str(tmp_path / "m.gif"))
    assert result.returncode == 0, result.stderr
    expected = voxtaichi.evaluate_mlp(body_from_id(ids[1], (3, 3))[None], weights[1:],
                                      max_env_steps=30)["fitness"][0]
    assert f"fitness {expected:.4f}" in result.stdout
    result = _cli("render", "--landscape", str(tmp_path / "without"), "--morphology", str(ids[0]),
                  "--out", str(tmp_path / "n.gif"))
    assert result.returncode == 2 and "--save-controllers" in result.stderr
    assert "Traceback" not in result.stderr and not (tmp_path / "n.gif").exists()
    result = _cli("draw", "--landscape", str(tmp_path / "with"), "--top", "1", "--cell-px", "10",
                  "--out", str(tmp_path / "top.png"))
    assert result.returncode == 0 and "1 bodies" in result.stdout, result.stderr
    img = np.asarray(Image.open(tmp_path / "top.png").convert("RGB"))[10:40, 10:40]
    # the best (fitness 1.0) is ids[1], the all-actuator reference body; not 1,2,4/4,0,0/4,4,4
    assert (img == render.COLORS[H_ACT]).all(axis=2).any()
    assert not (img == render.COLORS[SOFT]).all(axis=2).any()


def test_cli_render_bad_inputs_are_one_line(tmp_path):
    result = _cli("render", "--body", "3,3,1/0,0,0/1,1,1", "--out", str(tmp_path / "x.gif"))
    assert result.returncode == 2 and "not 4-connected" in result.stderr
    out = str(tmp_path / "x.gif")
    result = _cli("render", "--weights", str(tmp_path / "nope.npy"), "--out", out)
    assert result.returncode == 2 and "does not exist" in result.stderr
    np.save(tmp_path / "short.npy", np.zeros(7))
    result = _cli("render", "--weights", str(tmp_path / "short.npy"), "--out", out)
    assert result.returncode == 2 and "1417" in result.stderr and "Traceback" not in result.stderr
