"""The one reader of keyword values written as text (``cheetah3 run --set``,
``benchmarks/calibrate_tasks.py --set/--grid``)."""

import importlib.util
import pathlib

import pytest

from cheetah3_gym.envs.keywords import parse_grid, parse_numbers, parse_setting, parse_value


@pytest.mark.parametrize(
    "text, value",
    [
        ("true", True),
        ("False", False),
        ("TRUE", True),
        ("none", None),
        ("null", None),
        ("4", 4),
        ("-2", -2),
        ("0.15", 0.15),
        ("1e3", 1000.0),
        (".5", 0.5),
        (" 7 ", 7),
        ("60,120", (60, 120)),
        ("60:120", (60, 120)),
        ("0.5,1.0,1.5", (0.5, 1.0, 1.5)),
        ("bound", "bound"),
        ("trot-run", "trot-run"),
        ("stairs", "stairs"),
        ("abc", "abc"),
        ("true,false", (True, False)),
        ("6:bound", (6, "bound")),
    ],
)
def test_values(text, value):
    out = parse_value(text)
    assert out == value and type(out) is type(value)


@pytest.mark.parametrize(
    "text, message",
    [
        ("1,,2", r"'1,,2': empty element"),
        ("1,", r"'1,': empty element"),
        (",", r"',': empty element"),
        ("", r"expected a value \(empty text\)"),
        ("1,2:3", r"one separator kind"),
        ("nan", r"'nan': expected a finite number"),
        ("-inf", r"'-inf': expected a finite number"),
        ("1,inf", r"'inf': expected a finite number"),
    ],
)
def test_bad_values(text, message):
    with pytest.raises(ValueError, match=message):
        parse_value(text)


def test_settings_and_grids():
    assert parse_setting("sensor_noise=false") == ("sensor_noise", False)
    assert parse_setting("hold-s=2") == ("hold_s", 2)
    assert parse_setting("strength=60,120") == ("strength", (60, 120))
    assert parse_setting("note=a=b") == ("note", "a=b")
    for bad in ("rise", "=3", "1x=3", "a b=1"):
        with pytest.raises(ValueError, match="expected KEY=VALUE"):
            parse_setting(bad)
    assert parse_grid("strength=60:120,100:200") == ("strength", [(60, 120), (100, 200)])
    assert parse_grid("steps=4,6") == ("steps", [4, 6])
    with pytest.raises(ValueError, match="empty element"):
        parse_grid("steps=4,,6")
    with pytest.raises(ValueError, match="expected KEY=V1,V2"):
        parse_grid("steps")


def test_numbers_for_options():
    assert parse_numbers("0.5,1,1.5", "--speeds") == (0.5, 1.0, 1.5)
    assert parse_numbers("2", "--speeds") == (2.0,)
    assert parse_numbers("60:120", "--strength", min_count=2, max_count=2) == (60.0, 120.0)
    with pytest.raises(ValueError, match=r"--strength 'a,b': expected 2 comma-separated numbers"):
        parse_numbers("a,b", "--strength", min_count=2, max_count=2)
    with pytest.raises(ValueError, match=r"--strength '1,2,3': expected 2 comma-separated numbers, got 3"):
        parse_numbers("1,2,3", "--strength", min_count=2, max_count=2)
    with pytest.raises(ValueError, match=r"--speeds '1,,2': empty element"):
        parse_numbers("1,,2", "--speeds")
    with pytest.raises(ValueError, match=r"--speeds 'true': expected 1 or more comma-separated numbers"):
        parse_numbers("true", "--speeds")


def test_calibrate_tasks_reads_settings_with_the_same_parser(capsys):
    path = pathlib.Path(__file__).parents[2] / "benchmarks" / "calibrate_tasks.py"
    spec = importlib.util.spec_from_file_location("calibrate_tasks", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.parse_setting is parse_setting and mod.parse_grid is parse_grid
    with pytest.raises(SystemExit) as exc:
        mod.main(["--task", "stairs", "--set", "rise=1,,2"])
    assert exc.value.code == 2
    assert "empty element" in capsys.readouterr().err
    # A keyword the task refuses: one line, exit code 2.
    assert mod.main(["--task", "stairs", "--seeds", "1", "--set", "params=abc"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "params = 'abc'" in err[0]
