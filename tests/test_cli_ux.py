"""What a new user meets: train infers the marker set or refuses at once, evaluate refuses a model
of another set and warns about in-sample takes, runs the scenarios asked for, progress goes to
stderr as bars or plain lines, and every option's help gives its default."""

from __future__ import annotations

import argparse
import json
import shutil
import time

import pytest

from mocap_fill import progress as progress_module
from mocap_fill.cli import build_parser, main
from mocap_fill.progress import plain_line
from tests.conftest import SAMPLES, SHARED

GAIT_DIR = SHARED / "gait_pig"
needs_gait = pytest.mark.skipif(not GAIT_DIR.is_dir(), reason=f"{GAIT_DIR} is not present")


@pytest.fixture(autouse=True)
def normal_verbosity():
    yield
    progress_module.set_verbosity()


def _options(parser: argparse.ArgumentParser, path: str = "mocap-fill"):
    """(command, option, the command's help text without whitespace) for every option with a default."""
    text = "".join(parser.format_help().split())  # the formatter wraps long defaults, also at hyphens
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _options(sub, f"{path} {name}")
        elif action.option_strings and action.default not in (None, False, [], argparse.SUPPRESS):
            yield path, action, text


def test_every_option_with_a_default_shows_it_in_its_help():
    found = list(_options(build_parser()))
    assert len(found) > 15
    for path, action, text in found:
        assert "default:" + "".join(str(action.default).split()) in text, (path, action.option_strings)


@needs_gait
def test_train_on_gait_takes_refuses_cmu41_at_once_naming_pig59(tmp_path, capsys):
    started = time.perf_counter()
    assert main(["train", str(GAIT_DIR), "--marker-set", "cmu41", "--out", str(tmp_path / "M")]) == 1
    seconds = time.perf_counter() - started
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "they fit pig59: pass --marker-set pig59" in err, err
    assert seconds < 20  # one file's labels, not 26 takes read and segmented (39 s before the error)
    assert not (tmp_path / "M").exists()


@needs_gait
@pytest.mark.slow
def test_train_infers_pig59_from_gait_takes(tmp_path, capsys):
    inbox = tmp_path / "takes"
    inbox.mkdir()
    for name in ("HC002D25.c3d", "HC003B08.c3d"):
        shutil.copy(GAIT_DIR / name, inbox / name)
    assert main(["train", str(inbox), "--out", str(tmp_path / "M")]) == 0
    meta = json.loads((tmp_path / "M" / "model.json").read_text())
    assert meta["marker_set"]["name"] == "pig59"
    out, err = capsys.readouterr()
    assert "trained a pig59 model on 2 takes" in out
    assert "train: 2/2 takes (100%)" in err  # plain progress: stderr is not a terminal here


def test_quiet_train_prints_no_progress(tmp_path, capsys):
    assert main(["--quiet", "train", str(SAMPLES / "02_05.c3d"), "--out", str(tmp_path / "M")]) == 0
    out, err = capsys.readouterr()
    assert err == "" and "trained a cmu41 model on 1 takes" in out


def test_plain_progress_lines_give_the_count_and_time_left():
    assert plain_line("train", 3, 12, "takes", 30.0, "85_02.c3d") == (
        "train: 3/12 takes (25%), 30 s, about 1 min 30 s left: 85_02.c3d"
    )
    assert plain_line("fill", 12, 12, "takes", 3725.0) == "fill: 12/12 takes (100%), 1 h 2 min"


@pytest.fixture(scope="module")
def cmu_model(tmp_path_factory):
    out = tmp_path_factory.mktemp("model")
    assert main(["--quiet", "train", str(SAMPLES / "02_05.c3d"), "--out", str(out)]) == 0
    return out


@needs_gait
def test_evaluate_refuses_a_model_of_another_marker_set(cmu_model, tmp_path, capsys):
    args = ["evaluate", str(GAIT_DIR / "HC002D06.c3d"), "--model", str(cmu_model), "--report", str(tmp_path / "r")]
    assert main([*args, "--methods", "adaptive", "--missing", "5", "--seeds", "0"]) == 1
    assert "its markers are another set than the model's 'cmu41'" in capsys.readouterr().err
    assert not (tmp_path / "r" / "report.md").exists()


@pytest.mark.slow
def test_evaluate_warns_about_a_training_take_and_runs_only_the_scenarios_asked(cmu_model, tmp_path, capsys):
    report = tmp_path / "r"
    args = ["evaluate", str(SAMPLES / "02_05.c3d"), "--model", str(cmu_model), "--report", str(report)]
    args += ["--methods", "adaptive,spline", "--missing", "5", "--seeds", "0", "--scenarios", "protocol,S1"]
    assert main(args) == 0
    err = capsys.readouterr().err
    assert "02_05.c3d was one of the model's training files" in err
    results = json.loads((report / "results.json").read_text())
    assert set(results["scenarios"]) == {"protocol", "S1"}
    assert [t["name"] for t in results["in_sample_takes"]] == ["02_05.c3d"]
    text = (report / "report.md").read_text()
    assert "in-sample" in text and "| S1 |" in text and "S2" not in text.split("## Figures")[0]
    assert "evaluate: 4/4 fills (100%)" in err  # 2 scenarios x 1 seed x 1 take x 2 methods


def test_evaluate_refuses_an_unknown_scenario(capsys):
    args = ["evaluate", str(SAMPLES / "02_05.c3d"), "--report", "r", "--methods", "spline", "--scenarios", "nope"]
    assert main(args) == 1
    assert "--scenarios nope: use all or some of protocol,S1,S2,long,single,short" in capsys.readouterr().err


@pytest.mark.slow
def test_evaluate_figures_are_scaled_by_the_methods_not_the_interpolators(cmu_model, tmp_path, capsys):
    """On a held-out take spline's RMSE is far above adaptive's: the bars and per-frame lines of
    adaptive and trial-pca set the y-axis, spline's run off the top."""
    from mocap_core.evaluation.report import _plot_per_frame, _plot_rmse

    report = tmp_path / "r"
    args = ["--quiet", "evaluate", str(SAMPLES / "85_02.c3d"), "--model", str(cmu_model), "--report", str(report)]
    args += ["--methods", "adaptive,trial-pca,spline", "--missing", "10", "--seeds", "0", "--scenarios", "protocol"]
    assert main(args) == 0
    results = json.loads((report / "results.json").read_text())
    cells = results["scenarios"]["protocol"]["N=10"]
    assert cells["spline"]["rmse_mm"] > 3 * cells["adaptive"]["rmse_mm"]
    _, high = _plot_rmse(results, results["methods"], tmp_path / "rmse.png")
    assert max(cells[m]["rmse_mm"] for m in ("adaptive", "trial-pca")) < high < cells["spline"]["rmse_mm"]
    _, top = _plot_per_frame(results["per_frame_case"], tmp_path / "per_frame.png")
    spline = [e for e in results["per_frame_case"]["errors"]["spline"] if e is not None and e == e]
    assert top < max(spline)


@pytest.mark.slow
def test_demo_compares_the_methods_on_the_samples_both_fill(tmp_path, capsys):
    from mocap_fill.demo import run_demo

    run_demo(tmp_path)
    out = capsys.readouterr().out
    common = out.split("on the samples both the method and adaptive filled")[1]
    trial = next(line for line in common.splitlines() if line.startswith("trial-pca"))
    n5, n10 = (cell.strip() for cell in trial[len("trial-pca") :].split(")")[:2])
    assert n5.endswith("(100%") and n10.endswith("(90%"), trial  # trial-pca leaves RWRB at N=10
    ours_overall = float(next(line for line in out.splitlines() if line.startswith("adaptive")).split()[2])
    ours_common = float(n10.split("/")[1].split()[0])
    assert ours_common < ours_overall  # adaptive's hardest samples are the ones trial-pca leaves open


def test_progress_on_a_terminal_is_a_bar_with_the_time_left(monkeypatch):
    """On a terminal (a pseudo-terminal here) progress is tqdm's bar: count, bar and ETA."""
    import fcntl
    import io
    import os
    import pty
    import struct
    import termios

    from mocap_fill.progress import progress

    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 120, 0, 0))  # a terminal 120 columns wide
    terminal = io.TextIOWrapper(os.fdopen(slave, "wb", buffering=0), write_through=True)
    monkeypatch.setattr("sys.stderr", terminal)
    with progress("fill", 4, "takes") as step:
        for done in range(1, 5):
            step(done, 4, f"take{done}.c3d")
    terminal.flush()
    shown = ""
    while chunk := _read_ready(master):
        shown += chunk
    terminal.close()
    os.close(master)
    assert "fill: 100%" in shown and "4/4" in shown and "take4.c3d" in shown, shown
    assert "<" in shown  # tqdm's [elapsed<remaining]


def _read_ready(fd: int) -> str:
    import os
    import select

    return os.read(fd, 65536).decode(errors="replace") if select.select([fd], [], [], 0.5)[0] else ""
