"""Derives ``voxtaichi/data/fixed_worlds.json`` from EvoGym 2.0.0's source: every task whose world
file holds fixed voxels only (and whose robot is alone in it), its world and its robot's start cell;
and ``scene_worlds.json``: the tasks whose world file also holds passive bodies (rigid and soft
boxes, packages and beams, and soft terrain: objects mixing fixed and soft voxels), with those
bodies.

EvoGym's source comes from the package registry (``pip download --no-deps --no-binary :all:
--ignore-requires-python evogym==2.0.0``; EvoGym is not installed, and nothing of it is
imported). A task is a ``register(id=..., entry_point='evogym.envs.MODULE:CLASS')`` entry of
``evogym/envs/__init__.py``; its class's constructor loads one world file
(``EvoWorld.from_json(... 'NAME.json')``) and adds the robot at (x, y)
(``add_from_array('robot', body, X, Y, ...)``). Tasks whose constructors add other objects
are read from its constructor: Traverser's rigid blocks, a fixed list (``self.blocks``: [x, y,
size] of each ``rigid_{size}x{size}.json``, named ``block_{k}``), and Catcher's package and pegs,
placed at offsets EvoGym draws each episode (``random.randint(lo, hi)``; stored as the bodies at
offset 0 and the offsets' ranges). Any other task that adds objects is left out, with a line
saying why.

    python -m benchmarks.derive_worlds [--sdist evogym-2.0.0.tar.gz]
"""

from __future__ import annotations

import argparse
import ast
import json
import re
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

from voxtaichi.morphology import FIXED
from voxtaichi.scene import PassiveBody
from voxtaichi.worlds import WorldFileError, read_evogym_scene, world_entry

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "voxtaichi" / "data" / "fixed_worlds.json"
SCENES_OUT = ROOT / "voxtaichi" / "data" / "scene_worlds.json"
VERSION = "2.0.0"


def _sdist(folder: Path) -> Path:
    subprocess.run([sys.executable, "-m", "pip", "download", "--no-deps", "--no-binary", ":all:",
                    "--ignore-requires-python", f"evogym=={VERSION}", "-d", str(folder), "-q"],
                   check=True)
    return next(folder.glob(f"evogym-{VERSION}.tar.gz"))


def _class_source(module_text: str, name: str) -> str:
    start = re.search(rf"^class {name}\b.*$", module_text, re.M).start()
    following = re.search(r"^class \w+", module_text[start + 1:], re.M)
    return module_text[start: start + 1 + following.start()] if following else module_text[start:]


def tasks(envs: Path) -> list[tuple[str, str, str]]:
    """(task id, module, class) of every registered task, in registration order."""
    text = (envs / "__init__.py").read_text()
    return re.findall(r"id\s*=\s*'([^']+)',\s*entry_point\s*=\s*'evogym\.envs\.(\w+):(\w+)'", text)


def _blocks(init: str, sim_files: Path) -> dict | None:
    """The rigid blocks a constructor adds from its ``self.blocks`` list (Traverser's), by name,
    or None."""
    listed = re.search(r"self\.blocks = (\[.*?\])\n", init, re.S)
    if listed is None:
        return None
    blocks = ast.literal_eval(listed.group(1))
    for start, stop, step, y, size in re.findall(
            r"for i in range\((\d+), (\d+), (\d+)\):\s*self\.blocks\.append\(\[i, (\d+), (\d+)\]\)", init):
        blocks += [[i, int(y), int(size)] for i in range(int(start), int(stop), int(step))]
    out = {}
    for k, (x, y, size) in enumerate(blocks):
        _, _, _, bodies = read_evogym_scene(sim_files / f"rigid_{size}x{size}.json")
        (block,) = bodies.values()
        out[f"block_{k}"] = PassiveBody(f"block_{k}", block.cells, x, y)
    return out


def _placed_objects(init: str, sim_files: Path) -> tuple[dict | None, dict | None]:
    """The objects a constructor places at random offsets (Catcher's: ``package.set_pos(21 +
    self.offsetx, 41 + self.offsety)``, ...) at offset 0, by name, and the offsets' inclusive
    ranges {"x": [lo, hi], "y": [lo, hi]}; (None, None) for a constructor that places none."""
    found = re.findall(r"self\.offset([xy]) = random\.randint\((-?\d+), (-?\d+)\)", init)
    placed = re.findall(r"(\w+) = WorldObject\.from_json\(os\.path\.join\(self\.DATA_PATH, "
                        r"'(\w+)\.json'\)\)\s*\1\.set_pos\((\d+)\+self\.offsetx, (\d+)\+self\.offsety\)"
                        r"\s*\1\.rename\('(\w+)'\)", init)
    if not found or not placed:
        return None, None
    ranges = {axis: [int(lo), int(hi)] for axis, lo, hi in found}
    out = {}
    for _var, source, x, y, name in placed:
        _, _, fixed, bodies = read_evogym_scene(sim_files / f"{source}.json")
        cells = (next(iter(bodies.values())).cells if bodies else
                 tuple(tuple(FIXED * v for v in row) for row in next(iter(fixed.values())).cells))
        out[name] = PassiveBody(name, cells, int(x), int(y))
    return out, ranges


def derive(envs: Path) -> tuple[dict, dict, list[str]]:
    """The catalogues of fixed worlds and of worlds with passive bodies, and the lines saying
    which tasks were left out and why."""
    source = f"EvoGym {VERSION}: evogym/envs/__init__.py, evogym/envs/*.py, evogym/envs/sim_files/*.json"
    out, scenes, skipped = ({"source": source, "tasks": {}, "worlds": {}},
                            {"source": source, "tasks": {}, "worlds": {}}, [])
    for task, module, cls in tasks(envs):
        init = _class_source((envs / f"{module}.py").read_text(), cls).split("def step")[0]
        worlds = re.findall(r"EvoWorld\.from_json\(os\.path\.join\(self\.DATA_PATH, '([^']+)\.json'\)\)", init)
        robot = re.findall(r"add_from_array\(\s*'robot',\s*[\w.]+,\s*(\d+),\s*(\d+)", init)
        blocks = _blocks(init, envs / "sim_files")
        placed, offsets = _placed_objects(init, envs / "sim_files")
        blocks = blocks if placed is None else placed
        if len(worlds) != 1 or len(robot) != 1 or ("add_object" in init and blocks is None):
            skipped.append(f"{task}: its world is more than one file or adds objects")
            continue
        try:
            width, height, objects, bodies = read_evogym_scene(envs / "sim_files" / f"{worlds[0]}.json")
        except WorldFileError as err:
            skipped.append(f"{task}: {err}")
            continue
        bodies.update(blocks or {})
        catalogue = scenes if bodies else out
        world = worlds[0] if placed is None else task     # a world of its own: its bodies
        catalogue["worlds"][world] = world_entry(width, height, objects, bodies)
        catalogue["tasks"][task] = {"world": world, "start": [int(robot[0][0]), int(robot[0][1])]}
        if offsets:
            catalogue["tasks"][task]["offsets"] = offsets
    return out, scenes, skipped


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sdist", type=Path, help="EvoGym's source archive (default: downloaded)")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        sdist = args.sdist or _sdist(Path(tmp))
        with tarfile.open(sdist) as archive:
            archive.extractall(tmp, filter="data")
        catalogue, scenes, skipped = derive(Path(tmp) / f"evogym-{VERSION}" / "evogym" / "envs")
    OUT.parent.mkdir(parents=True, exist_ok=True)
    for path, data in ((OUT, catalogue), (SCENES_OUT, scenes)):
        path.write_text(json.dumps(data, indent=1) + "\n")
        print(f"wrote {path}: {len(data['tasks'])} tasks, {len(data['worlds'])} worlds")
    for line in skipped:
        print(f"left out {line}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
