"""Usage errors are one line: every numeric option of every command, given a value below its
minimum (or above its maximum), an unknown command or option, a value of the wrong type."""

import pytest
import typer

import cli


def _commands(command, path=()):
    """(path, command) of every leaf command of the app."""
    children = getattr(command, "commands", None)
    if not children:
        yield path, command
        return
    for name, child in children.items():
        yield from _commands(child, (*path, name))


def _bounded_options():
    cases = []
    for path, command in _commands(typer.main.get_command(cli.app)):
        for param in command.params:
            if not getattr(param, "opts", None) or param.opts[0][:2] != "--":
                continue
            low, high = getattr(param, "min", None), getattr(param, "max", None)
            step = 1 if isinstance(low if low is not None else high, int) else 0.5
            if low is not None:
                cases.append((path, param.opts[0], low - step))
            if high is not None:
                cases.append((path, param.opts[0], high + step))
    return cases


CASES = _bounded_options()


def _one_line(capsys, argv) -> str:
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    assert code == 2, (argv, out, err)
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), (argv, err)
    assert "Traceback" not in err and "Usage:" not in err
    return lines[0]


def test_the_app_has_bounded_options_to_check():
    assert len(CASES) >= 30 and len({path for path, _, _ in CASES}) >= 10, CASES


@pytest.mark.parametrize("path, option, value", CASES,
                         ids=[f"{' '.join(p)} {o}={v}" for p, o, v in CASES])
def test_an_out_of_range_value_is_one_line_naming_its_option(capsys, path, option, value):
    line = _one_line(capsys, [*path, option, str(value)])
    assert f"'{option}'" in line, line
    assert " ".join(path) in line


def test_unknown_commands_options_and_values_of_the_wrong_type_are_one_line(capsys):
    assert "No such command 'bogus'" in _one_line(capsys, ["bogus"])
    assert "No such option: --rank" in _one_line(capsys, ["analyze", "ranking", "--rank", "0"])
    assert "'--batch-size'" in _one_line(capsys, ["sweep", "--batch-size", "x"])


def test_help_still_prints_and_a_group_alone_shows_its_help(capsys):
    assert cli.main(["--help"]) == 0
    assert "Usage: cli.py" in capsys.readouterr().out
    assert cli.main(["coopt"]) == 2
    assert "afpo" in capsys.readouterr().err


@pytest.mark.parametrize("argv", [["coopt", "afpo", "--grid", "1x2"], ["sweep", "--grid", "1x1"],
                                  ["coopt", "mip", "--grid", "6x6"]])
def test_a_grid_without_viable_bodies_or_out_of_range_is_one_line(capsys, argv):
    assert "grid" in _one_line(capsys, argv)


def test_the_smallest_grids_with_viable_bodies_are_accepted():
    from evo.coopt.algorithms import CooptConfig
    from evo.landscape.sweep import SweepConfig
    from voxtaichi.morphology import enumerate_viable

    for grid in ("1x3", "3x1"):
        assert CooptConfig("afpo", grid=grid).grid == SweepConfig(grid=grid).grid == grid
        assert len(enumerate_viable(grid)) > 0


def test_draw_refuses_an_id_list_with_a_body_that_is_not_viable(capsys, tmp_path):
    line = _one_line(capsys, ["draw", "--ids", "93,5", "--grid", "3x3", "--out", str(tmp_path / "d.png")])
    assert "not viable" in line and "[5]" in line
    assert not (tmp_path / "d.png").exists()
