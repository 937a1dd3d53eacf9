"""The ``mocap-fill`` commands (train, fill, info, evaluate, demo), each a thin call into mocap_core."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from mocap_core.batch_report import write_batch_report
from mocap_core.fill_job import (
    FILE_ERRORS,
    OUTPUT_SUFFIXES,
    Chosen,
    FileFilled,
    failure_line,
    fill_file,
    read_for_model,
)
from mocap_core.fillers.liu2006 import LiuMcMillanFiller
from mocap_core.fillers.parameters import coerce_params, parse_assignments, parse_int_list
from mocap_core.fillers.registry import check_settings, filler_settings
from mocap_core.io.c3d import C3DError
from mocap_core.io.files import atomic_write
from mocap_core.io.isolated import marker_labels_isolated, read_take_isolated
from mocap_core.io.locking import folder_lock, remove_stale_parts
from mocap_core.io.model_store import model_identity, save_model
from mocap_core.kernels.gaps import gap_runs
from mocap_core.markerset import MarkerSet
from mocap_core.methods import build_methods
from mocap_core.sessions import SessionTakes
from mocap_core.take import Take, model_mismatch
from mocap_fill.inputs import check_fits, expand_inputs, inputs_with_outputs, resolve_marker_set
from mocap_fill.progress import progress, say


def training_params(items: list[str], seed: int | None) -> dict:
    """``--param`` and ``--seed`` of ``train``, checked against liu2006's hyper-parameters."""
    params = coerce_params("liu2006 training", LiuMcMillanFiller().get_params(), parse_assignments(items))
    if seed is not None:
        if "seed" in params and params["seed"] != seed:
            raise ValueError(f"--seed {seed} and --param seed={params['seed']} disagree")
        params["seed"] = seed
    return params


def fill_settings(method: str, items: list[str], max_std_mm: float | None, max_r95_mm: float | None = None) -> dict:
    """``--set``, ``--max-std-mm`` and ``--max-r95-mm`` of ``fill``, checked against the method's
    fill-time settings."""
    given: dict[str, object] = dict(parse_assignments(items, "--set"))
    limits = {"max_std_mm": max_std_mm, "max_r95_mm": max_r95_mm}
    given.update({key: value for key, value in limits.items() if value is not None})
    try:
        return check_settings(method, given)
    except ValueError as exc:
        for key, value in limits.items():
            if value is not None and key in str(exc).split(";")[0]:
                option = "--" + key.replace("_", "-")
                raise ValueError(f"{option}: method {method} gives no uncertainty; use adaptive") from None
        raise


def cmd_train(args: argparse.Namespace) -> int:
    params = training_params(args.param, args.seed)  # bad settings fail before any file is read
    files = expand_inputs(args.inputs)
    marker_set = resolve_marker_set(args.marker_set, files)
    estimator = LiuMcMillanFiller(**params)
    takes, segments = [], []
    t0 = time.perf_counter()
    with progress("train", len(files), "takes") as step:
        for done, path in enumerate(files, 1):
            check_fits(path, marker_set)  # a file of another set stops the training at once
            takes.append(read_take_isolated(path, marker_set))
            segments.append(estimator.segment_take(takes[-1]))
            step(done, len(files), path.name)
    say(f"train: {marker_set.name} model from {len(takes)} takes: clusters, local models and forest")
    model = estimator.fit(takes, segments=segments)
    seconds = time.perf_counter() - t0
    save_model(model, args.out)
    print(
        f"trained a {marker_set.name} model on {len(takes)} takes ({model.n_training_frames_} complete frames) in "
        f"{seconds:.1f} s: {model.n_segments_} segments, {model.n_local_models_} local models; saved to {args.out}"
    )
    return 0


def cmd_fill(args: argparse.Namespace) -> int:
    pairs = inputs_with_outputs(args.inputs)
    settings = fill_settings(args.method, args.set, args.max_std_mm, args.max_r95_mm)
    out_dir = _output_folder(Path(args.out), [path for path, _ in pairs])
    methods, marker_set = build_methods([args.method], args.model, {args.method: settings})
    filler = methods[args.method]
    run_record: dict = {"method": filler.method, "settings": filler_settings(filler)}
    if args.model:
        run_record["model"] = {"path": str(Path(args.model).resolve()), "sha256": model_identity(args.model)}
    subject_takes: list[Take] = []
    if args.subject_take:
        subject_takes = _subject_takes(args.subject_take, marker_set, args.method)  # checked before the lookup
        filler = filler.for_subject(subject_takes)
        run_record["subject_takes"] = [{"path": str(Path(t.source_path)), "sha256": t.sha256} for t in subject_takes]
    uses_sessions = getattr(args, "session", "on") != "off" and args.method == "adaptive" and marker_set is not None
    sessions = SessionTakes([path for path, _ in pairs], marker_set) if uses_sessions else None
    base_filler = methods[args.method]
    out_dir.mkdir(parents=True, exist_ok=True)
    failures: list[dict] = []
    filled: list[FileFilled] = []
    claimed: dict[Path, Path] = {}
    with folder_lock(out_dir, timeout_s=args.lock_timeout_s):
        remove_stale_parts(out_dir)  # left by a killed run; no other job writes here now
        for path, relative in pairs:
            target = out_dir / relative.with_suffix(OUTPUT_SUFFIXES.get(args.format, path.suffix))
            try:
                if target.resolve() == path.resolve():
                    raise C3DError(f"{path}: refusing to write over the input file")
                if target in claimed:
                    raise C3DError(f"{path}: its output {target} is already taken by {claimed[target]}; skipped")
                claimed[target] = path
                chosen_set = marker_set or _marker_set_option(args.marker_set, path)
                take, labels = read_for_model(path, chosen_set, args.format == "trc", model_set=marker_set is not None)
                take_filler, record = filler, run_record
                if sessions is not None:
                    take_filler, record = _with_session(base_filler, filler, subject_takes, sessions, path, run_record)
                done = fill_file(path, Chosen(take_filler, take, labels, record), [target])
            except FILE_ERRORS as exc:
                failures.append({"file": str(path), "reason": failure_line(path, exc)})
                print(f"mocap-fill: {failures[-1]['reason']}", file=sys.stderr)
                continue
            filled.append(done)
            n_filled, n_left = done.result.n_filled, done.result.n_unfilled
            print(f"{path.name}: filled {n_filled} samples, {n_left} left missing -> {target}")
        if args.report:
            write_batch_report(out_dir, [d.report_path for d in filled], failures)
    if failures:
        print(f"mocap-fill: {len(failures)} of {len(pairs)} inputs failed", file=sys.stderr)
        return 1
    return 0


def _with_session(base, filler, subject_takes: list[Take], sessions: SessionTakes, path: Path, record: dict):
    """The filler for ``path`` given its session's other takes (and any ``--subject-take``), and
    its run record naming them; a session take that cannot be used is skipped and said so."""
    mates, session = sessions.for_take(path)
    if session is None:
        return filler, record
    for line in session["skipped"]:
        print(f"mocap-fill: {line}", file=sys.stderr)
    if mates:
        filler = base.for_subject(subject_takes + mates)
    return filler, record | {"session": session}


def _output_folder(out: Path, inputs: list[Path]) -> Path:
    """``--out`` as a folder, refused in one line when it is a file (one of the inputs, say)."""
    if out.exists() and not out.is_dir():
        which = " (one of the inputs)" if any(out.resolve() == p.resolve() for p in inputs) else ""
        raise ValueError(f"--out {out}: is a file{which}; give the folder to write the filled takes into")
    return out


def _subject_takes(paths: list[str], marker_set: MarkerSet | None, method: str) -> list[Take]:
    """The ``--subject-take`` files, read as the model's marker set; a bad one stops the fill
    before anything is written."""
    if method != "adaptive" or marker_set is None:
        raise ValueError("--subject-take needs --method adaptive and its --model: only adaptive places unseen markers")
    takes = []
    for path in map(Path, paths):
        take = read_take_isolated(path, marker_set)
        if reason := model_mismatch(take, marker_labels_isolated(path)):
            raise C3DError(f"{path}: {reason}")
        takes.append(take)
    return takes


def _marker_set_option(spec: str, path: Path) -> MarkerSet | None:
    """None for 'file' (all the file's marker points), else the named or inferred set."""
    return None if spec == "file" else resolve_marker_set(spec, [path])


def describe(path: Path, marker_set_spec: str) -> str:
    take = read_take_isolated(path, _marker_set_option(marker_set_spec, path))
    observed = take.observed
    lines = [
        f"{path}",
        f"  frames: {take.n_frames}  rate: {take.frame_rate:g} Hz  duration: {take.n_frames / take.frame_rate:.2f} s",
        f"  markers: {take.n_markers} ({take.marker_set.name}), observed {observed.mean():.1%} of samples",
        f"  marker set: {' '.join(take.labels)}",
        "  marker  gaps  longest(frames)  missing",
    ]
    for column, label in enumerate(take.labels):
        runs = gap_runs(observed[:, column])
        longest = max((b - a for a, b in runs), default=0)
        note = "  absent from file" if not observed[:, column].any() else ""
        lines.append(f"  {label:<8}{len(runs):>5}{longest:>17}{(~observed[:, column]).mean():>9.1%}{note}")
    if take.ignored_points:
        shown = ", ".join(take.ignored_points[:20]) + (", ..." if len(take.ignored_points) > 20 else "")
        lines.append(f"  ignored points ({len(take.ignored_points)}, not in the marker set or computed): {shown}")
    return "\n".join(lines)


def cmd_info(args: argparse.Namespace) -> int:
    failures = 0
    paths = expand_inputs(args.inputs)
    if args.plot and len(paths) > 1:
        raise ValueError("--plot draws one take: give one FILE")
    for path in paths:
        try:
            print(describe(path, args.marker_set))
            if args.plot:
                from mocap_core.gap_picture import draw_gap_picture

                take = read_take_isolated(path, _marker_set_option(args.marker_set, path))
                labels = marker_labels_isolated(path)
                target = Path(args.plot)
                atomic_write(
                    target, lambda tmp, take=take, labels=labels: draw_gap_picture(take, tmp, file_labels=labels)
                )
                print(f"  gap picture: {target}")
        except FILE_ERRORS as exc:
            failures += 1
            print(f"mocap-fill: {failure_line(path, exc)}", file=sys.stderr)
    return 1 if failures else 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    from mocap_core.evaluation.runner import run_evaluation
    from mocap_core.evaluation.scoring import SCENARIO_GROUPS

    report = Path(args.report)
    groups = [g.strip() for g in args.scenarios.split(",") if g.strip()] if args.scenarios != "all" else None
    unknown = [g for g in groups or [] if g not in SCENARIO_GROUPS]
    if unknown or groups == []:
        raise ValueError(f"--scenarios {args.scenarios}: use all or some of {','.join(SCENARIO_GROUPS)}")
    with progress("evaluate", 1, "fills") as step:
        results = run_evaluation(
            expand_inputs(args.inputs),
            args.model,
            [m.strip() for m in args.methods.split(",") if m.strip()],
            parse_int_list(args.missing),
            parse_int_list(args.seeds),
            report,
            settings=_per_method(args.set),
            groups=groups,
            step=step,
        )
    for take in results.get("in_sample_takes", []):
        print(
            f"mocap-fill: warning: {take['name']} was one of the model's training files (sha256 "
            f"{take['sha256'][:16]}...): its scores are in-sample",
            file=sys.stderr,
        )
    group = "protocol" if "protocol" in results["scenarios"] else next(iter(results["scenarios"]))
    rows = results["scenarios"][group]
    print("RMSE mm per missing marker | " + " | ".join(rows))
    for method in results["methods"]:
        print(f"{method:<26} | " + " | ".join(f"{rows[n][method]['rmse_mm']:.1f}" for n in rows))
    print(f"report: {report / 'report.md'}")
    return 0


def _per_method(items: list[str]) -> dict[str, dict[str, str]]:
    """``--set METHOD.KEY=VALUE`` -> {METHOD: {KEY: VALUE}}."""
    out: dict[str, dict[str, str]] = {}
    for key, value in parse_assignments(items, "--set").items():
        method, dot, name = key.partition(".")
        if not dot:
            raise ValueError(f"--set {key}={value}: expected METHOD.KEY=VALUE, e.g. adaptive.prior_frames=500")
        out.setdefault(method, {})[name] = value
    return out


def cmd_demo(args: argparse.Namespace) -> int:
    from mocap_fill.demo import run_demo, run_pipeline_demo

    run_demo(Path(args.workdir), seed=args.seed)
    if not args.no_pipeline:
        run_pipeline_demo(Path(args.workdir).resolve(), seed=args.seed)
    return 0
