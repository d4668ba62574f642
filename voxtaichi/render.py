"""Pictures of robots: Walker-v0 episode frames, GIF/MP4 animations and morphology grids.

Rendering only reads positions (the simulator never imports this module). Frames are drawn
with PIL polygons (fast: a 500-step episode renders in about a second); colours follow EvoGym's
renderer, which the paper's figures show: rigid black, soft grey, horizontal actuators orange,
vertical actuators blue-teal; the ground is a row of fixed (black) voxels, and the world is
drawn with y up, one voxel being 0.1 simulation units.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from voxtaichi.morphology import EMPTY, FIXED, H_ACT, RIGID, SOFT, V_ACT, validate_body
from voxtaichi.npy import load_array
from voxtaichi.physics import constants as c

# EvoGym's renderer colours (SimulatorCPP/Interface.cpp), as 8-bit RGB.
COLORS = {
    EMPTY: (255, 255, 255),
    RIGID: (38, 38, 38),          # 0.15 grey, as EvoGym's rigid and fixed voxels
    FIXED: (38, 38, 38),
    SOFT: (191, 191, 191),        # 0.75 grey
    H_ACT: (253, 140, 58),        # orange, EvoGym's colour at rest length
    V_ACT: (105, 173, 213),       # teal-blue, EvoGym's colour at rest length
}
BACKGROUND = (244, 245, 247)
GRID_LINE = (204, 204, 204)
MAJOR_LINE = (160, 164, 170)
EDGE = (0, 63, 92)                # surface edges of robots and ground
GOAL = (214, 39, 40)
TEXT = (20, 20, 20)
_LIGHT_END = {H_ACT: (255, 245, 235), V_ACT: (247, 251, 255)}   # actuator at full extension
_DARK_END = {H_ACT: (127, 39, 4), V_ACT: (8, 48, 107)}          # actuator fully contracted

GROUND_TOP = c.VOXEL_SIZE                       # Walker-v0's ground: one row of fixed voxels


@dataclass(frozen=True)
class FrameConfig:
    """How episode frames look.

    Attributes:
        width, height: frame size in pixels.
        voxel_px: pixels per voxel edge (0.1 simulation units).
        ground_px: height of the ground's top surface above the frame's bottom edge, pixels.
        follow: the camera follows the robot's centre of mass (x); otherwise it stays where
            the episode started (or at `camera_x` given to `Renderer.frame`).
        shade: actuators are drawn lighter when stretched and darker when contracted, as
            EvoGym draws them.
        supersample: draw at this multiple of the size and downsample (anti-aliasing).
    """

    width: int = 480
    height: int = 240
    voxel_px: int = 24
    ground_px: int = 48
    follow: bool = True
    shade: bool = True
    supersample: int = 2

    def __post_init__(self):
        for name in ("width", "height", "voxel_px", "supersample"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be a positive integer, got {getattr(self, name)}")
        if not 0 <= self.ground_px < self.height:
            raise ValueError(f"ground_px must be in [0, height), got {self.ground_px}")


_FONTS: dict = {}


def _font(size: int):
    if size not in _FONTS:
        try:
            _FONTS[size] = ImageFont.load_default(size=size)
        except (TypeError, ImportError, OSError):     # PIL without FreeType: bitmap font
            _FONTS[size] = ImageFont.load_default()
    return _FONTS[size]


class Renderer:
    """Draws one body's frames from point positions, in its task's world.

    Args:
        body: int [R, C] material grid (row 0 on top).
        config: frame settings.
        task: the task (or its name; default Walker-v0): its fixed voxels are drawn, and its
            goal line where it has one along x.

    Raises:
        InvalidBodyError: if the body is not a valid (connected, non-empty) body.
    """

    def __init__(self, body, config: FrameConfig = FrameConfig(), task=None):
        from voxtaichi.scene import compile_for_task
        from voxtaichi.tasks.rules import Reach
        from voxtaichi.tasks.suite import DEFAULT_TASK, get_task

        self.body = validate_body(body, min_actuators=0)
        self.config = config
        self.task = get_task(task or DEFAULT_TASK)
        world = self.task.terrain.arrays()
        self.terrain_corners, self.terrain_surface = world.corners, world.surface
        self.goal_x = next((e.cells * c.VOXEL_SIZE for e in self.task.endings
                            if isinstance(e, Reach) and e.axis == 0), None)
        cb = compile_for_task(self.body[None], self.task, min_actuators=0).compiled[0]
        self.n_points = cb.n_points                        # the scene's: robot, passive bodies
        self.robot_points = cb.n_robot_points
        self.corners = cb.voxel_corners                    # [V, 4] TL, TR, BR, BL
        self.surface = cb.voxel_surface                    # [V, 4] top, right, bottom, left
        robot = cb.objects == 0
        self.materials = np.concatenate(
            [self.body[cb.voxel_cells[robot, 0], cb.voxel_cells[robot, 1]],
             *(passive.simulated[passive.simulated != 0] for passive in self.task.passive)])

    def _draw_terrain(self, draw, to_px, w: int, h: int, ss: int) -> None:
        """The world's fixed voxels in view, filled, with their surface sides as edges."""
        corners = self.terrain_corners
        px = np.stack(to_px(corners[..., 0], corners[..., 1]), axis=-1)       # [V, 4, 2]
        seen = ((px[..., 0].max(1) >= -ss) & (px[..., 0].min(1) <= w + ss)
                & (px[..., 1].max(1) >= -ss) & (px[..., 1].min(1) <= h + ss))
        for v in np.flatnonzero(seen):
            (x0, y0), (x1, y1) = px[v, 0], px[v, 2]
            draw.rectangle([x0, y0, x1, y1], fill=COLORS[RIGID])
        for v in np.flatnonzero(seen):
            for side in range(4):
                if self.terrain_surface[v, side]:
                    a, b = px[v, side], px[v, (side + 1) % 4]
                    draw.line([tuple(a), tuple(b)], fill=EDGE, width=ss)

    def center_of_mass(self, positions: np.ndarray) -> np.ndarray:
        """Mean point position [2] of the robot's positions among [P, 2] (its points come
        first; later rows, a scene's passive bodies and padding, are ignored)."""
        return np.asarray(positions, dtype=np.float64)[:self.robot_points].mean(axis=0)

    def _colors(self, quads: np.ndarray) -> list[tuple[int, int, int]]:
        out = []
        for v, material in enumerate(self.materials):
            base = COLORS[int(material)]
            if self.config.shade and material in (H_ACT, V_ACT):
                q = quads[v]
                if material == H_ACT:       # top and bottom sides are actuated
                    length = np.hypot(*(q[1] - q[0])) + np.hypot(*(q[2] - q[3]))
                else:                       # left and right sides
                    length = np.hypot(*(q[3] - q[0])) + np.hypot(*(q[2] - q[1]))
                strain = float(np.clip(length / (2 * c.VOXEL_SIZE) - 1.0, -1.0, 1.0))
                end = _LIGHT_END[int(material)] if strain > 0 else _DARK_END[int(material)]
                w = abs(strain)
                base = tuple(int(round(b + (e - b) * w)) for b, e in zip(base, end))
            out.append(base)
        return out

    def frame(self, positions: np.ndarray, camera_x: float | None = None,
              text: tuple[str, ...] = (), camera_y: float | None = None) -> np.ndarray:
        """One frame.

        Args:
            positions: float [P, 2] point positions in simulation units (EvoGym point order;
                rows past the body's point count are ignored).
            camera_x: x (simulation units) at the frame's centre; default the robot's centre
                of mass.
            text: lines written in the top-left corner.
            camera_y: the height drawn `ground_px` above the frame's bottom; default Walker's
                ground top, raised as far as keeps the robot's centre of mass below 60% of
                the frame's height (climbing, or starting high).

        Returns:
            uint8 [height, width, 3] RGB image.
        """
        cfg = self.config
        ss = cfg.supersample
        w, h = cfg.width * ss, cfg.height * ss
        pos = np.asarray(positions, dtype=np.float64)[:self.n_points]
        if not np.isfinite(pos).all():
            raise ValueError("positions must be finite for every point of the body")
        robot = pos[:self.robot_points]
        if camera_x is None:
            camera_x = float(robot[:, 0].mean())
        scale = cfg.voxel_px * ss / c.VOXEL_SIZE              # pixels per simulation unit
        ground_y = h - cfg.ground_px * ss                     # pixel row of y = base
        if camera_y is None:
            camera_y = max(GROUND_TOP, float(robot[:, 1].mean()) - 0.6 * ground_y / scale)
        base = camera_y

        def to_px(x, y):
            return (x - camera_x) * scale + w / 2, ground_y - (y - base) * scale

        img = Image.new("RGB", (w, h), BACKGROUND)
        draw = ImageDraw.Draw(img)
        # world grid: one line per voxel, as EvoGym; every 10th (1 unit) darker
        x_lo = int(np.floor((camera_x - w / 2 / scale) / c.VOXEL_SIZE))
        x_hi = int(np.ceil((camera_x + w / 2 / scale) / c.VOXEL_SIZE))
        for i in range(x_lo, x_hi + 1):
            px = to_px(i * c.VOXEL_SIZE, 0.0)[0]
            draw.line([(px, 0), (px, h)], fill=MAJOR_LINE if i % 10 == 0 else GRID_LINE,
                      width=ss)
        y_hi = int(np.ceil(base / c.VOXEL_SIZE + ground_y / scale / c.VOXEL_SIZE))
        y_lo = int(np.floor(base / c.VOXEL_SIZE - (h - ground_y) / scale / c.VOXEL_SIZE))
        for j in range(y_lo, y_hi + 1):
            py = to_px(0.0, j * c.VOXEL_SIZE)[1]
            draw.line([(0, py), (w, py)], fill=GRID_LINE, width=ss)
        self._draw_terrain(draw, to_px, w, h, ss)
        gy0 = to_px(0.0, GROUND_TOP)[1]
        goal_px = -10 * w if self.goal_x is None else to_px(self.goal_x, 0.0)[0]
        if -ss <= goal_px <= w + ss:
            draw.line([(goal_px, 0), (goal_px, gy0)], fill=GOAL, width=2 * ss)
        # robot: deformed quads, then surface edges
        px = np.stack(to_px(pos[:, 0], pos[:, 1]), axis=1)
        quads = pos[self.corners]
        for v, color in enumerate(self._colors(quads)):
            draw.polygon([tuple(px[i]) for i in self.corners[v]], fill=color)
        for v in range(len(self.corners)):
            for side in range(4):
                if self.surface[v, side]:
                    a, b = self.corners[v, side], self.corners[v, (side + 1) % 4]
                    draw.line([tuple(px[a]), tuple(px[b])], fill=EDGE, width=ss)
        if ss > 1:
            img = img.reduce(ss)
        draw = ImageDraw.Draw(img)
        # x labels below the ground at every unit, then the overlay text
        font = _font(max(8, cfg.height // 20))
        label_y = cfg.height - cfg.ground_px + cfg.voxel_px + 2
        if label_y < cfg.height - 8 and base == GROUND_TOP:
            for i in range(x_lo, x_hi + 1):
                if i % 10 == 0:
                    lx = ((i * c.VOXEL_SIZE - camera_x) * scale + w / 2) / ss
                    draw.text((lx + 2, label_y), f"{i * c.VOXEL_SIZE:.0f}", fill=TEXT, font=font)
        if -ss <= goal_px <= w + ss:
            draw.text((goal_px / ss + 4, cfg.height * 0.3), "goal", fill=GOAL, font=font)
        text_font = _font(max(8, cfg.height // 16))
        y = 4
        for line in text:
            draw.text((6, y), line, fill=TEXT, font=text_font)
            y += max(8, cfg.height // 16) + 3
        return np.asarray(img)


def episode_frame_steps(env_steps: int, stride: int = 1) -> np.ndarray:
    """Env steps drawn for an episode of `env_steps` steps: 0, stride, 2 stride, ... and the last.

    Raises:
        ValueError: if stride < 1 or env_steps < 0.
    """
    if stride < 1:
        raise ValueError(f"stride must be >= 1, got {stride}")
    if env_steps < 0:
        raise ValueError(f"env_steps must be >= 0, got {env_steps}")
    steps = np.arange(0, env_steps + 1, stride)
    if steps[-1] != env_steps:
        steps = np.append(steps, env_steps)
    return steps


def render_episode(body, positions: np.ndarray, fitness: np.ndarray | None = None,
                   stride: int = 1, config: FrameConfig = FrameConfig(),
                   task=None) -> list[np.ndarray]:
    """Frames of one episode, with env step and fitness so far written on each.

    Args:
        body: int [R, C] material grid.
        positions: float [T+1, P, 2] point positions after each env step (entry 0: initial),
            NaN after termination, as `rollout_open_loop` / `evaluate_mlp` return them.
        fitness: float [T+1] fitness so far after each env step (optional).
        stride: draw every `stride`-th env step (the last one is always drawn).
        config: frame settings.
        task: the task whose world is drawn (default Walker-v0).

    Returns:
        list of uint8 [height, width, 3] frames, one per drawn env step.
    """
    renderer = Renderer(body, config, task)
    positions = np.asarray(positions, dtype=np.float64)
    if positions.ndim != 3 or positions.shape[2] != 2 or positions.shape[1] < renderer.n_points:
        raise ValueError(f"positions must have shape [T+1, >= {renderer.n_points}, 2], got "
                         f"{positions.shape}")
    if fitness is not None:
        fitness = np.asarray(fitness, dtype=np.float64)
        if fitness.shape != positions.shape[:1]:
            raise ValueError(f"fitness must have shape ({len(positions)},), got {fitness.shape}")
    alive = np.isfinite(positions[:, :renderer.n_points]).all(axis=(1, 2))
    if not alive[0]:
        raise ValueError("the initial positions are not finite")
    last = int(np.flatnonzero(alive).max())
    camera0 = float(renderer.center_of_mass(positions[0])[0])
    frames = []
    for t in episode_frame_steps(last, stride):
        lines = [f"step {t}/{len(positions) - 1}"]
        if fitness is not None and np.isfinite(fitness[t]):
            lines[0] += f"   fitness {fitness[t]:+.3f}"
        com_x = float(renderer.center_of_mass(positions[t])[0])
        lines.append(f"distance {com_x - camera0:+.2f}")
        if t == last < len(positions) - 1:
            goal = renderer.goal_x is not None and com_x > renderer.goal_x
            lines.append("goal reached" if goal else "episode ended")
        frames.append(renderer.frame(positions[t], None if config.follow else camera0,
                                     tuple(lines)))
    return frames


class MissingEncoderError(RuntimeError):
    """An MP4 was asked for but no encoder (imageio-ffmpeg or PyAV) is installed."""


def mp4_available() -> bool:
    """Whether an MP4 encoder for imageio (imageio-ffmpeg or PyAV) is installed."""
    import importlib.util
    return any(importlib.util.find_spec(m) is not None for m in ("imageio_ffmpeg", "av"))


def save_animation(frames, path, fps: float = 25) -> Path:
    """Writes frames as an animated GIF (".gif") or an MP4 video (".mp4").

    Args:
        frames: sequence of uint8 [H, W, 3] images.
        path: output file; the suffix picks the format.
        fps: frames per second (GIF frame times are whole centiseconds).

    Raises:
        ValueError: no frames, or an unknown suffix.
        MissingEncoderError: MP4 asked for but no encoder installed.
    """
    path = check_animation_path(path)
    frames = list(frames)
    if not frames:
        raise ValueError("no frames to save")
    if fps <= 0:
        raise ValueError(f"fps must be positive, got {fps}")
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".gif":
        images = [Image.fromarray(np.asarray(f, dtype=np.uint8)).quantize(
            colors=128, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE)
            for f in frames]
        duration = max(20, int(round(100.0 / fps)) * 10)
        images[0].save(path, save_all=True, append_images=images[1:], duration=duration, loop=0,
                       optimize=False, disposal=1)
    else:
        import imageio.v3 as iio
        iio.imwrite(path, np.stack(frames), fps=fps, codec="libx264")
    return path


def check_animation_path(path) -> Path:
    """Checks that `path` names a format `save_animation` can write (before simulating).

    Raises:
        ValueError: unknown suffix; MissingEncoderError: ".mp4" without an encoder.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ValueError(f"unknown animation format {path.suffix!r} ({path}): use .gif or .mp4")
    if suffix == ".mp4" and not mp4_available():
        raise MissingEncoderError("writing MP4 needs an encoder: pip install imageio-ffmpeg "
                                  "(or write a .gif)")
    return path


class WeightsFileError(ValueError):
    """A controller file is missing, unreadable or not weights for the body; names the file."""


def load_weights(path, grid, task=None) -> np.ndarray:
    """A controller's flat MLP weights from a .npy file (shape [W] or [1, W]).

    Raises:
        WeightsFileError: no such file, not a plain .npy array (pickles are never loaded),
            or not the finite weights of one controller for `grid`.
    """
    path = Path(path)
    hint = ("give the .npy of one controller's flat float weights for this body's grid "
            "(e.g. from a sweep run with --save-controllers)")
    if not path.is_file():
        raise WeightsFileError(f"weights file {path} does not exist; {hint}")
    try:
        weights = load_array(path)
        if weights.dtype.kind != "f":  # saved controllers are floats; ints or bools are not one
            raise ValueError(f"dtype {weights.dtype}, not float")
        return check_weights(weights, grid, source=f"weights file {path}", task=task)
    except ValueError as err:
        text = " ".join(str(err).split())[:160]
        if not text.startswith(f"weights file {path}"):
            text = f"weights file {path}: not a controller's weights ({text})"
        raise WeightsFileError(f"{text}; {hint}") from None


def check_weights(weights, grid, source: str = "weights", task=None) -> np.ndarray:
    """Flat float64 [W] weights of one MLP controller for bodies of `grid` (rows, cols).

    Raises:
        ValueError: wrong shape, length or non-finite values.
    """
    from voxtaichi.mlp import mlp_dims

    n_weights = mlp_dims(tuple(grid), task=task).n_params
    weights = np.asarray(weights)
    if weights.ndim == 2 and weights.shape[0] == 1:
        weights = weights[0]
    if weights.ndim != 1 or weights.dtype.kind not in "fiu":
        raise ValueError(f"{source}: expected a 1-D numeric array of {n_weights} weights, got "
                         f"shape {weights.shape} ({weights.dtype})")
    if len(weights) != n_weights:
        raise ValueError(f"{source}: {grid[0]}x{grid[1]} bodies need {n_weights} MLP weights"
                         f"{'' if task is None else ' on ' + str(getattr(task, 'name', task))}, "
                         f"got {len(weights)}")
    weights = weights.astype(np.float64)
    if not np.isfinite(weights).all():
        raise ValueError(f"{source}: weights must be finite")
    return weights


def simulate_episode(body, weights=None, max_env_steps: int | None = None,
                     period: int = 4, precision: str = "f64", arch: str = "cpu",
                     task=None) -> dict:
    """One episode of `task` (default Walker-v0) for rendering: the paper's MLP controller if
    `weights` are given, else the default open-loop gait (`voxtaichi.gaits.travelling_wave`).

    Args:
        body: int [R, C] material grid.
        weights: float [W] flat MLP parameters (W = 1417 for 3x3 bodies on Walker-v0), or None.
        max_env_steps: time limit in env steps (default: the task's horizon).
        period: control steps per gait cycle of the open-loop gait.

    Returns:
        dict: positions [T+1, P, 2] (NaN after termination), rewards [T], fitness_curve [T+1]
        (rewards so far minus 0.05 per control step started, NaN after termination),
        fitness (float), env_steps (int), done_at (int, -1 if none).

    Raises:
        InvalidBodyError: invalid body; ValueError: wrong weights.
    """
    from voxtaichi.gaits import travelling_wave
    from voxtaichi.rollout import evaluate_mlp, rollout_open_loop
    from voxtaichi.tasks.base import protocol
    from voxtaichi.tasks.suite import DEFAULT_TASK, get_task

    body = validate_body(body)
    task = get_task(task or DEFAULT_TASK)
    max_env_steps = task.horizon if max_env_steps is None else max_env_steps
    if max_env_steps < 1:
        raise ValueError(f"max_env_steps must be >= 1, got {max_env_steps}")
    repeat, penalty = protocol(task)
    if weights is None:
        actions = travelling_wave(body.shape, -(-max_env_steps // repeat), period)
        out = rollout_open_loop(body[None], actions[None], action_repeat=repeat,
                                max_env_steps=max_env_steps, precision=precision, arch=arch,
                                task=task)
    else:
        weights = check_weights(weights, body.shape, task=task)
        out = evaluate_mlp(body[None], weights[None], precision=precision, arch=arch,
                           max_env_steps=max_env_steps, action_repeat=repeat,
                           record_positions=True, task=task)
    rewards = out["rewards"][0]
    env_steps = int(out["env_steps"][0])
    t = np.arange(len(rewards) + 1)
    curve = np.concatenate([[0.0], np.cumsum(np.nan_to_num(rewards))])
    curve = curve - penalty * (-(-t // repeat))
    curve[t > env_steps] = np.nan
    return dict(positions=out["positions"][0], rewards=rewards, fitness_curve=curve,
                fitness=float(out["fitness"][0]), env_steps=env_steps,
                done_at=int(out["done_at"][0]))


def render_walk(body, out, weights=None, max_env_steps: int | None = None,
                stride: int = 2, fps: float = 25, config: FrameConfig = FrameConfig(),
                period: int = 4, precision: str = "f64", arch: str = "cpu", task=None) -> dict:
    """Simulates one episode (`simulate_episode`) and writes it as a GIF or MP4 (`out`).

    Returns:
        dict: path, n_frames, fitness, env_steps, done_at, and the seconds spent simulating
        and rendering (sim_seconds, render_seconds).
    """
    check_animation_path(out)
    start = time.perf_counter()
    episode = simulate_episode(body, weights, max_env_steps, period, precision, arch, task)
    mid = time.perf_counter()
    frames = render_episode(body, episode["positions"], episode["fitness_curve"], stride, config,
                            task)
    path = save_animation(frames, out, fps)
    return dict(path=path, n_frames=len(frames), fitness=episode["fitness"],
                env_steps=episode["env_steps"], done_at=episode["done_at"],
                sim_seconds=mid - start, render_seconds=time.perf_counter() - mid)


# ---------------------------------------------------------------------- morphology pictures
def draw_bodies(bodies, n_cols: int | None = None, cell_px: int = 16,
                labels=None, gap_px: int | None = None) -> np.ndarray:
    """Draws bodies as small grids of coloured cells (empty cells white), in a table.

    Args:
        bodies: a body int [R, C] or a sequence of bodies (grids may differ in size; each
            tile is as large as the largest grid).
        n_cols: tiles per row (default: all in one row, at most 10).
        cell_px: pixels per voxel.
        labels: optional text under each tile (e.g. morphology ids or fitness; "\n" starts
            a new line).
        gap_px: space between tiles (default: one cell).

    Returns:
        uint8 [H, W, 3] RGB image (white background), e.g. for `plt.imshow` or PIL.

    Raises:
        InvalidBodyError: if a body is invalid (bad codes, empty, not connected; any number
        of actuators is drawn); ValueError: bad sizes or label count.
    """
    arr = bodies if isinstance(bodies, (list, tuple)) else np.asarray(bodies)
    if isinstance(arr, np.ndarray) and arr.ndim == 2:
        arr = [arr]
    grids = [validate_body(b, min_actuators=0) for b in arr]
    if not grids:
        raise ValueError("no bodies to draw")
    if cell_px < 2:
        raise ValueError(f"cell_px must be >= 2, got {cell_px}")
    if labels is not None:
        labels = [str(s) for s in labels]
        if len(labels) != len(grids):
            raise ValueError(f"got {len(labels)} labels for {len(grids)} bodies")
    n = len(grids)
    n_cols = min(n, 10) if n_cols is None else max(1, min(int(n_cols), n))
    n_rows = -(-n // n_cols)
    gap = cell_px if gap_px is None else int(gap_px)
    rows = max(g.shape[0] for g in grids)
    cols = max(g.shape[1] for g in grids)
    font_px = max(8, int(cell_px * 0.75))
    font = _font(font_px)
    n_lines = max(len(s.split("\n")) for s in labels) if labels else 0
    label_h = n_lines * (font_px + 3) + 3 if labels else 0
    tile_w, tile_h = cols * cell_px, rows * cell_px + label_h
    width = n_cols * tile_w + (n_cols + 1) * gap
    height = n_rows * tile_h + (n_rows + 1) * gap
    img = Image.new("RGB", (width, height), (255, 255, 255))
    draw = ImageDraw.Draw(img)
    outline = (90, 90, 90)
    line = max(1, cell_px // 12)
    for k, grid in enumerate(grids):
        x0 = gap + (k % n_cols) * (tile_w + gap)
        y0 = gap + (k // n_cols) * (tile_h + gap)
        for r in range(grid.shape[0]):
            for col in range(grid.shape[1]):
                box = [x0 + col * cell_px, y0 + r * cell_px,
                       x0 + (col + 1) * cell_px - 1, y0 + (r + 1) * cell_px - 1]
                material = int(grid[r, col])
                draw.rectangle(box, fill=COLORS[material],
                               outline=(225, 225, 225) if material == EMPTY else outline,
                               width=line)
        if labels:
            for j, text in enumerate(labels[k].split("\n")):
                tw = draw.textlength(text, font=font)
                draw.text((x0 + (tile_w - tw) / 2, y0 + rows * cell_px + 3 + j * (font_px + 3)),
                          text, fill=TEXT, font=font)
    return np.asarray(img)


def save_image(image: np.ndarray, path) -> Path:
    """Writes an RGB image (e.g. from `draw_bodies` or `Renderer.frame`) to PNG/JPEG/etc."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        Image.fromarray(np.asarray(image, dtype=np.uint8)).save(path)
    except (KeyError, ValueError) as err:
        raise ValueError(f"cannot write image {path}: {err}") from None
    return path
