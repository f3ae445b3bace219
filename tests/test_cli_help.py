"""What a newcomer meets first: every command's help and description, every option's
help, ``bench --only``'s sections, and a misspelt scenario name (issue 23, "Help and
errors"). In this process: ``rollobs_app.cli.main`` with ``capsys``."""

import argparse
from pathlib import Path

import pytest

from rollobs_app.cli import bench as cli_bench
from rollobs_app.cli import main, parser

pytestmark = pytest.mark.unit

ROOT = Path(__file__).resolve().parent.parent
LOG = ROOT / "tests" / "data" / "synthetic_log.csv"


def subcommands():
    """The parser's subcommands action (argparse has no public way to list them)."""
    (sub,) = [a for a in parser()._actions if isinstance(a, argparse._SubParsersAction)]
    return sub


def commands() -> dict[str, argparse.ArgumentParser]:
    """The subcommands' parsers by name."""
    return dict(subcommands().choices)


def listed() -> dict[str, str]:
    """The one-line help of each subcommand, as the top-level help lists it."""
    return {a.dest: a.help for a in subcommands()._choices_actions}


def help_of(capsys, *argv) -> str:
    """What ``rollobs *argv --help`` prints (it exits 0), whitespace folded."""
    with pytest.raises(SystemExit) as e:
        main([*argv, "--help"])
    assert e.value.code == 0
    out, err = capsys.readouterr()
    assert err == ""
    return " ".join(out.split())


def one_error_line(capsys, argv) -> str:
    """``rollobs *argv``'s one-line error (exit status 2, nothing on stdout)."""
    assert main([str(a) for a in argv]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.startswith("rollobs: error: ") and err.count("\n") == 1, err
    return err


@pytest.mark.parametrize("name", sorted(commands()))
def test_every_command_has_a_help_line_and_a_description(capsys, name):
    assert len(listed()[name] or "") > 20, name
    description = commands()[name].description
    assert description and len(description.split()) >= 8, name
    assert " ".join(description.split()) in help_of(capsys, name)


def test_the_top_level_help_says_serve_prints_a_url(capsys):
    text = help_of(capsys)
    serve = listed()["serve"]
    assert "URL" in serve and "in the browser" not in serve
    assert " ".join(serve.split()) in text
    assert "rollobs COMMAND --help" in text


@pytest.mark.parametrize("name", sorted(commands()))
def test_every_option_says_what_it_does(name):
    for action in commands()[name]._actions:
        label = "/".join(action.option_strings) or action.dest
        text = action.help or ""
        assert text != argparse.SUPPRESS and len(text.split()) >= 3, f"{name} {label}: {text!r}"
        assert not text.lower().startswith("the same as"), f"{name} {label}: {text!r}"


def test_bench_only_lists_every_registered_section(capsys):
    names = cli_bench.sections()
    from rollobs_app.bench import registry

    assert set(names) == set(registry.SECTIONS) and {"accuracy", "dashboard", "targets"} <= set(names)
    assert f"one of: {', '.join(names)}; repeatable" in help_of(capsys, "bench")


def test_an_unknown_bench_section_lists_them_all(capsys):
    err = one_error_line(capsys, ["bench", "--only", "accuracy", "--only", "acuracy"])
    assert "unknown section acuracy " in err
    assert f"(known: {', '.join(cli_bench.sections())})" in err


def scenario_argvs(tmp_path, name):
    return {
        "run": ["run", name],
        "serve": ["serve", name],
        "serve --scenario": ["serve", "--scenario", name],
        "sweep": ["sweep", name, "--vary", "run.seed=0:1:lin:2", "--export", tmp_path / "sweep.csv"],
        "estimate": ["estimate", LOG, "--scenario", name],
        "figures": ["figures", name, "--out", tmp_path / "figures"],
    }


@pytest.mark.parametrize("command", list(scenario_argvs(Path("."), "x")))
def test_a_misspelt_scenario_name_suggests_the_closest_and_rollobs_scenarios(capsys, tmp_path, command):
    if command == "figures":
        pytest.importorskip("matplotlib")
    err = one_error_line(capsys, scenario_argvs(tmp_path, "paper_mu_splt")[command])
    assert err.startswith("rollobs: error: paper_mu_splt: ")
    assert "did you mean paper_mu_split?" in err and "`rollobs scenarios`" in err
    assert not (tmp_path / "sweep.csv").exists() and not (tmp_path / "figures").exists()


def test_a_name_like_no_bundled_one_still_points_to_rollobs_scenarios(capsys):
    err = one_error_line(capsys, ["run", "xyzzy"])
    assert err.startswith("rollobs: error: xyzzy: ") and "did you mean" not in err
    assert "`rollobs scenarios`" in err


@pytest.mark.parametrize("path", ["none.toml", "sub/paper_mu_split"])
def test_a_missing_scenario_file_says_the_file_is_missing(capsys, tmp_path, path):
    missing = tmp_path / path
    err = one_error_line(capsys, ["run", missing])
    assert err == f"rollobs: error: {missing}: cannot read: No such file or directory\n"
