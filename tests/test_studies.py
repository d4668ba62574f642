"""Every committed analysis under studies/ rerun: the commands of the study's scripts, on the
committed records, write exactly the committed JSON numbers (docs/reproduction.md,
docs/landscape.md, docs/learning.md and the studies' READMEs quote them), and no committed JSON
file is left that those commands no longer write. Figures are not compared."""

import json
import math
import shlex
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # cli.py, the command line the scripts run, is no installed module
import cli  # noqa: E402

STUDIES = ROOT / "studies"
NOT_NUMBERS = {"manifest.json", "lock.json"}  # a record directory's manifest; a run's lock


def committed_analyses() -> dict[str, set[str]]:
    """The JSON files under studies/ that are analysis outputs, by folder (relative to
    studies/): every JSON file but those of record directories (landscapes and co-optimization
    runs, which hold a manifest.json) and run locks."""
    folders: dict[str, set[str]] = {}
    for path in STUDIES.rglob("*.json"):
        if path.name in NOT_NUMBERS or (path.parent / "manifest.json").exists():
            continue
        folders.setdefault(path.parent.relative_to(STUDIES).as_posix(), set()).add(path.name)
    return folders


def _glob(pattern: str) -> str:
    """A shell glob of the scripts, expanded in the shell's (sorted) order, from the root."""
    return " ".join(p.relative_to(ROOT).as_posix() for p in sorted(ROOT.glob(pattern)))


def _runs(dirs: str) -> str:
    return " ".join(f"--runs {d}" for d in dirs.split())


def _study_analysis(grid: str) -> list[str]:
    """studies/study.sh step 5 for studies/GRID: `analyze all` on the landscape, the
    co-optimizers' records and the control-only runs of the 5 best bodies of T, in that order
    (the bodies as `landscape best` lists them, from the committed updated landscape)."""
    s = f"studies/{grid}"
    best = CliRunner().invoke(cli.app, shlex.split(
        f"landscape best --dir {s}/landscape-updated --n 5 --ids-only"))
    assert best.exit_code == 0, best.output
    bodies = " ".join(f"{s}/control-only-{b}" for b in best.stdout.split())
    return [f"analyze all --landscape {s}/landscape {_runs(_glob(f'{s}/coopt-*') + ' ' + bodies)}"]


def _landscape_analyses(study: str) -> list[str]:
    """studies/2x2-tasks/README.md: the landscape analyses of studies/STUDY alone, for a study
    whose co-optimizers still run."""
    return [f"analyze {a} --landscape studies/{study}/landscape" for a in ("ranking", "distribution", "ruggedness")]


def _task_studies() -> list[tuple[str, str]]:
    """studies/2x2-tasks/run.sh's complete studies: (task, study folder) of each of its STUDIES
    whose `analyze all` has run and whose landscape of medians exists."""
    script = (STUDIES / "2x2-tasks" / "run.sh").read_text()
    listed = [item.split("=", 1) for item in script.split('STUDIES="', 1)[1].split('"', 1)[0].split()]
    return [(task, s) for task, s in listed
            if (ROOT / s / "analysis" / "report.json").is_file() and (ROOT / s / "landscape-robust").is_dir()]


def _robust_landscape_analyses(study: str) -> list[str]:
    """studies/study.sh step 1b: studies/STUDY's landscape of medians (`landscape robust`)
    against its sweep, and its distribution and ruggedness."""
    s = f"studies/{study}"
    return [f'analyze compare --a {s}/landscape --b {s}/landscape-robust '
            f'--labels "as swept,median under perturbations" --name robust-vs-swept',
            *(f"analyze {a} --landscape {s}/landscape-robust" for a in ("distribution", "ruggedness"))]


# Each committed analysis folder (relative to studies/) and the commands that wrote it, copied
# from where the study says (each is given --out last, the folder re-derived into); a callable:
# commands needing a look at the records first.
S, T, P = "studies/2x2", "studies/2x2-trainers", "studies/learning-pilot"
DERIVATIONS = {
    # studies/study.sh step 5, as studies/2x2/run.sh runs it (report.json, naming the inputs, too)
    **{p.parent.relative_to(STUDIES).as_posix(): lambda grid=p.parent.parent.name: _study_analysis(grid)
       for p in sorted(STUDIES.glob("*/analysis/report.json"))},
    # studies/2x2/learning/run.sh, its last step
    "2x2/learning/analysis": lambda: [
        f"analyze learning --landscape {S}/landscape "
        f"{_runs(f'{S}/coopt-afpo {S}/coopt-mip ' + _glob(f'{S}/learning/*-runs-*'))}"],
    # studies/learning-pilot/README.md
    "learning-pilot/analysis-learning": [
        f"analyze learning --landscape {S}/landscape --runs {P}/afpo --runs {P}/afpo-es-1 "
        f"--runs {P}/afpo-es-3 --runs {P}/afpo-grad-3-runs-0-1 --runs {P}/afpo-grad-3-runs-2-3"],
    # studies/2x2-tasks/README.md: a task study's landscape analyses while its co-optimizers run
    **{f"{p.parent.name}/landscape-analysis": _landscape_analyses(p.parent.name)
       for p in sorted(STUDIES.glob("*/landscape-analysis"))},
    # studies/2x2-tasks/run.sh: the trainer against open-loop gaits, for every complete study
    "2x2-tasks/trainer-vs-gaits": [
        command for task, s in _task_studies()
        for g in [f"studies/2x2-tasks/robust-gaits/{task}.csv"]
        for command in (
            f'analyze compare --a {g} --b {s}/landscape '
            f'--labels "best of 12 open-loop gaits,paper\'s trainer (as swept)" --name swept-{task}',
            f'analyze compare --a {g} --b {s}/landscape-updated --updated '
            f'--labels "best of 12 open-loop gaits,T (the best any run found)" --name T-{task}',
            f'analyze compare --a {g} --b {s}/landscape-updated --updated --robust '
            f'--labels "best gait\'s median under perturbations,T (the best any run found)" '
            f'--name robust-T-{task}',
            f'analyze compare --a {g} --b {s}/landscape-robust --robust '
            f'--labels "best gait\'s median under perturbations,trainer\'s median under perturbations" '
            f'--name robust-both-{task}')],
    # studies/study.sh step 1b: a study's landscape of medians
    **{f"{p.parent.name}/landscape-robust-analysis": _robust_landscape_analyses(p.parent.name)
       for p in sorted(STUDIES.glob("*/landscape-robust-analysis"))},
    # docs/reproduction.md (the 2x3 probe)
    "2x3/probe-analysis": ["analyze ranking --landscape studies/2x3/landscape-probe-20gen"],
    # studies/2x2-trainers/run.sh
    "2x2-trainers/trainers": [
        f'analyze compare --a {T}/landscape --b {T}/landscape-pgpe --labels "paper AFPO,PGPE" '
        f'--name pgpe-vs-afpo',
        f'analyze compare --a {T}/landscape-v1 --b {T}/landscape --labels "trainer v1,paper AFPO (v2)" '
        f'--name afpo-v2-vs-v1',
        f'analyze compare --a {T}/landscape --b {T}/landscape-seed1-top --common '
        f'--labels "paper AFPO seed 0,paper AFPO seed 1" --name afpo-seed1-vs-seed0-top'],
}


# Analysis numbers may differ in the last bits between CPUs: scipy's BCa bootstrap sums with
# NumPy's vector kernels, whose grouping depends on the vector width. Measured on the 2x2 study
# with NumPy's AVX-512 kernels against its AVX2 ones (NPY_DISABLE_CPU_FEATURES=X86_V4): 23
# bootstrap band values of fitness-change.json differ, by at most 6 ulp; every other number is
# identical. The records themselves are compared nowhere here: they are exact.
ULPS = 16


def assert_same_numbers(got, want, path=""):
    """Equal JSON, floats within ULPS units in the last place."""
    if isinstance(want, dict):
        assert isinstance(got, dict) and sorted(got) == sorted(want), path
        for key in want:
            assert_same_numbers(got[key], want[key], f"{path}/{key}")
    elif isinstance(want, list):
        assert isinstance(got, list) and len(got) == len(want), path
        for i, (g, w) in enumerate(zip(got, want)):
            assert_same_numbers(g, w, f"{path}[{i}]")
    elif isinstance(want, float) and isinstance(got, float) and math.isfinite(want):
        assert abs(got - want) <= ULPS * math.ulp(max(abs(got), abs(want))), (path, got, want)
    else:
        assert got == want, (path, got, want)


def test_number_comparison_is_tight():
    assert_same_numbers({"a": [1.0, 2]}, {"a": [1.0 + 8 * math.ulp(1.0), 2]})
    with pytest.raises(AssertionError):
        assert_same_numbers({"a": [1.0]}, {"a": [1.0 + 64 * math.ulp(1.0)]})
    with pytest.raises(AssertionError):
        assert_same_numbers({"a": 3}, {"a": 3.0000001})


def test_every_committed_analysis_has_its_derivation():
    """A committed analysis folder without its commands here is never rerun: fail instead."""
    assert set(committed_analyses()) == set(DERIVATIONS)


def _derive(folder: str, out: Path) -> None:
    commands = DERIVATIONS[folder]
    for command in commands() if callable(commands) else commands:
        args = shlex.split(command) + ["--out", str(out)]
        result = CliRunner().invoke(cli.app, args)
        assert result.exit_code == 0, (command, result.output, result.exception)


@pytest.mark.parametrize("folder", sorted(DERIVATIONS))
def test_the_studys_commands_reproduce_every_committed_number(folder, tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)                  # the scripts' relative paths, as report.json names them
    monkeypatch.setenv("VOXTAICHI_CACHE", str(tmp_path / "cache"))   # the morphology graphs
    out = tmp_path / "out"
    _derive(folder, out)
    committed = STUDIES / folder
    written = {p.name for p in out.glob("*.json")}
    # a committed file the commands no longer write (or a new one never committed) fails here
    assert committed_analyses()[folder] == written
    for name in sorted(written):
        assert_same_numbers(json.loads((out / name).read_text()),
                            json.loads((committed / name).read_text()), f"{folder}/{name}")


@pytest.mark.parametrize("study", sorted(p.parent.name for p in STUDIES.glob("*/landscape-robust")))
def test_a_committed_landscape_of_medians_reproduces_its_first_chunk(study):
    """A record too costly to rederive whole here (17 episodes a body): `landscape robust`'s
    (studies/study.sh step 1b). Its first chunk re-run from the sweep's controllers, exactly."""
    from analysis.robust_landscape import robust_chunk
    from evo.landscape import records
    robust = STUDIES / study / "landscape-robust"
    manifest = records.read_manifest(robust)
    lo, hi, path = records.chunk_files(ROOT / manifest["source"]["landscape"])[0]
    source = records.read_chunks([path], records.check_chunk(path).names)
    got, difference = robust_chunk(source, manifest["grid"], manifest["task"]["name"],
                                   manifest["perturbation"]["n"], manifest["perturbation"]["relative"])
    want = records.read_chunks([robust / records.chunk_name(lo, hi)], got.column_names)
    assert difference == 0.0 and got.equals(want)


def test_the_committed_findings_table_is_the_one_the_analyses_give(monkeypatch):
    """studies/2x2-tasks/findings.md: run.sh's `analyze findings` over its complete studies
    (docs/generality.md quotes it)."""
    monkeypatch.chdir(ROOT)                  # run.sh's relative paths
    studies = " ".join(f"--study {task}={s}/analysis" for task, s in _task_studies())
    result = CliRunner().invoke(cli.app, shlex.split(f"analyze findings {studies}"))
    assert result.exit_code == 0, result.output
    assert result.stdout == (STUDIES / "2x2-tasks" / "findings.md").read_text()
