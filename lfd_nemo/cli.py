"""The `lfd-nemo` command line: parse arguments, set up logging and progress bars, call the library.

Exit codes (docs/design.md): 0 success; 2 bad input or usage (one line on stderr, no traceback);
1 internal error (traceback); 130 interrupted by Ctrl-C (finished work is kept).

Each subcommand has a `_cmd_<name>(args) -> int` handler that turns the argparse namespace
into typed library arguments; the library never sees the namespace.
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import logging
import os
import sys
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

from lfd_nemo import __version__
from lfd_nemo.errors import InputError
from lfd_nemo.fileio import ENVIRONMENT_ERRNOS, describe_os_error

if TYPE_CHECKING:  # the pipeline (torch) is imported by the commands that need it
    from lfd_nemo.pipeline import ExtractResult

logger = logging.getLogger("lfd_nemo")
T = TypeVar("T")


class _Parser(argparse.ArgumentParser):
    """argparse that reports usage errors as one line and exit code 2 (its default too)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


# --------------------------------------------------------------------------------------------
# subcommands


@contextlib.contextmanager
def _csv_sink(output: Path | None) -> Iterator[Callable[[str], None]]:
    """A ``write(line)`` for CSV rows: to stdout as they come, or atomically to `output`.

    A file output is a temporary file in its folder until the last row is written, so a
    failure or Ctrl-C leaves the previous file (or none).
    """
    from lfd_nemo.fileio import OutputError, atomic_target, output_error

    if output is None:

        def stdout_error(err: OSError) -> OutputError:  # e.g. `> /dev/full`
            _silence_stdout()
            return OutputError(f"cannot write to standard output: {describe_os_error(err)}")

        def write(line: str) -> None:
            try:
                sys.stdout.write(line + "\n")
            except BrokenPipeError:
                raise
            except OSError as err:
                raise stdout_error(err) from None

        yield write
        try:
            sys.stdout.flush()
        except BrokenPipeError:
            raise
        except OSError as err:
            raise stdout_error(err) from None
        return

    with atomic_target(output) as tmp:
        fh = open(tmp, "w", encoding="utf-8", newline="\n")  # noqa: SIM115 - closed below
        done = False
        try:

            def write_file(line: str) -> None:
                try:
                    fh.write(line + "\n")
                except OSError as err:
                    raise output_error(output, err) from None

            yield write_file
            try:
                fh.flush()
                os.fsync(fh.fileno())
            except OSError as err:
                raise output_error(output, err) from None
            done = True
        finally:
            try:
                fh.close()
            except OSError as err:  # a full disk fails the close's flush too
                if done:
                    raise output_error(output, err) from None


def _train_config(args: argparse.Namespace):  # -> lfd_nemo.train.TrainConfig
    import yaml

    from lfd_nemo.config import load_yaml, yaml_error_line
    from lfd_nemo.train import TrainConfig

    overrides: dict[str, object] = {}
    for item in args.set or []:
        key, sep, value = item.partition("=")
        if not sep:
            raise InputError(f"--set expects KEY=VALUE, got {item!r}")
        try:
            overrides[key.strip().replace("-", "_")] = load_yaml(value)
        except yaml.YAMLError as err:
            raise InputError(
                f"--set {item!r}: the value is not valid YAML ({yaml_error_line(err)})"
            ) from None
    for key in ("steps", "seed", "time_budget", "restarts", "height", "precision"):
        value = getattr(args, key)
        if value is not None:
            if key in overrides:  # the flag used to win without a word
                flag = "--" + key.replace("_", "-")
                raise InputError(f"'{key}' is given twice, by {flag} and by --set: give one")
            overrides[key] = value
    return TrainConfig.from_dict(overrides)


def _detector_output(path: Path, inputs: list[Path], config: Any) -> None:
    """`train -o`: a ``.pt`` path whose ``.pt`` and ``.json`` destroy no input, on a disk with
    room for them."""
    from lfd_nemo.detector import saved_bytes
    from lfd_nemo.fileio import check_output, check_room

    if path.suffix != ".pt":
        raise InputError(
            f"detector output '{path}' must end in .pt (its metadata is written next to it as "
            f"{path.with_suffix('.json').name}): e.g. -o {path.with_suffix('.pt')}"
        )
    check_output(path, inputs=inputs, what="detector")
    check_output(path.with_suffix(".json"), inputs=inputs, what="detector metadata")
    shape = (config.depth, config.channels, config.extent, config.half_blocks)
    check_room(path.parent, saved_bytes(*shape), what=f"detector '{path.name}'")


def _save_trained(detector: Any, path: Path) -> None:
    """Write the trained detector; where `path` cannot be written after all (the disk filled
    during the training), write it to the temporary folder instead and say where, so that
    the training is not lost."""
    import shutil
    import tempfile

    try:
        detector.save(path)
    except InputError as err:
        try:
            folder = Path(tempfile.mkdtemp(prefix="lfd-nemo-train-"))
        except OSError:
            raise err from None
        spare = folder / path.name
        try:
            detector.save(spare)
        except InputError:
            shutil.rmtree(folder, ignore_errors=True)
            raise err from None
        raise InputError(
            f"{err}; the trained detector was written to '{spare}' (and its .json) instead: "
            f"move both there once there is room"
        ) from None


def _record_inputs(detector: Any, positive: Path, negatives: list[Path], config: Any) -> None:
    """The provenance `extract` writes into its detectors: the fingerprint (the key under
    which `extract` would cache this detector) and the videos."""
    from lfd_nemo.pipeline import fingerprint, record_inputs
    from lfd_nemo.video import file_digest

    fp = fingerprint(file_digest(positive), [file_digest(n) for n in negatives], config.to_dict())
    record_inputs(detector, positive, negatives, fp)


def _cmd_train(args: argparse.Namespace) -> int:
    from tqdm import tqdm
    from tqdm.contrib.logging import logging_redirect_tqdm

    from lfd_nemo.fileio import remove_stale_temps
    from lfd_nemo.spec import NAME_PATTERN
    from lfd_nemo.train import train_detector

    if args.name is not None and not NAME_PATTERN.fullmatch(args.name):  # before training
        raise InputError(
            f"--name {args.name!r} is not a valid object name: use lowercase letters, digits, "
            f"'_' and '-'"
        )
    config = _train_config(args)
    _detector_output(args.output, [args.positive, *args.negative], config)
    remove_stale_temps(args.output.parent)
    bar = None  # made at the first step: an error in the inputs comes without a bar before it

    def on_step(step: int, total: int, losses: dict[str, float]) -> None:
        nonlocal bar
        if args.quiet:
            return
        if bar is None:
            bar = tqdm(total=total, desc="train", unit="step", dynamic_ncols=True, leave=True)
        bar.total = total
        bar.n = step
        if step % 5 == 0 or step == total:
            bar.set_postfix(
                var=f"{losses['variation']:.3f}",
                slow=f"{losses['slowness']:.4f}",
                pres=f"{losses['presence']:.3f}",
                refresh=False,
            )
            bar.refresh()

    redirect = logging_redirect_tqdm() if not args.quiet else contextlib.nullcontext()
    try:
        with redirect:
            detector = train_detector(args.positive, args.negative, config, on_step=on_step)
    finally:
        if bar is not None:
            bar.close()
    interrupted = bool(detector.metadata.get("interrupted"))
    if interrupted and not args.keep_interrupted:
        raise KeyboardInterrupt  # main() says that nothing was written
    if args.name:
        detector.name = args.name
    _record_inputs(detector, args.positive, args.negative, config)
    _save_trained(detector, args.output)
    if interrupted:
        print(
            f"lfd-nemo: interrupted; wrote the best model so far to {args.output} "
            f"(--keep-interrupted)",
            file=sys.stderr,
        )
        return 130
    agreement = detector.metadata.get("agreement")
    logger.info(
        "wrote %s (%.1f s, threshold %.3f%s)",
        args.output,
        detector.metadata["seconds"],
        detector.threshold,
        ""
        if agreement is None
        else f", centre on what moves in {100 * agreement:.0f} % of held-out frames",
    )
    return 0


def _started(chunks: Iterator[T]) -> Iterator[T]:
    """`chunks` with its first item already taken: the video is opened and decoded before
    any output, so a bad one leaves stdout empty instead of a lone CSV header."""
    first = next(chunks, None)
    return itertools.chain([] if first is None else [first], chunks)


def _cmd_detect(args: argparse.Namespace) -> int:
    from lfd_nemo.agreement import self_check_note
    from lfd_nemo.detector import Detector
    from lfd_nemo.fileio import check_output, metadata_path, remove_stale_temps
    from lfd_nemo.streams import detect_chunks

    _stdout_open(args.output)
    detector = Detector.load(args.detector)
    if args.output is not None:
        inputs = [args.detector, metadata_path(args.detector), args.video]
        check_output(args.output, inputs=inputs)
        remove_stale_temps(args.output.parent)  # a killed run's half-written file
    n = 0
    chunks = _started(detect_chunks(detector, args.video))
    if (note := self_check_note(detector.metadata)) is not None:  # after the input checks
        logger.warning("%s: %s", args.detector, note)
    _say_other_camera(detector.metadata, args.detector, args.video)
    with _csv_sink(args.output) as write:
        write("frame,x,y,confidence,present,x0,y0,x1,y1")
        for det in chunks:
            for i in range(len(det)):
                x, y = det.xy[i]
                box = ",,," if det.box is None else ",".join(f"{v:.2f}" for v in det.box[i])
                write(f"{n},{x:.2f},{y:.2f},{det.confidence[i]:.4f},{int(det.present[i])},{box}")
                n += 1
    if args.output is not None:
        logger.info("wrote %d detections to %s", n, args.output)
    return 0


def _say_other_camera(metadata: dict, detector: Path, video: Path) -> None:
    """Warn where `video` has another aspect ratio than the detector's training video (from
    its metadata; a detector without one is not checked): it is another camera's, and the
    network sees it squashed (`coords.other_aspect`)."""
    from lfd_nemo.coords import other_aspect
    from lfd_nemo.video import video_size

    trained = metadata.get("original_size")
    ok = isinstance(trained, list) and len(trained) == 2
    if not (ok and all(isinstance(v, (int, float)) and v > 0 for v in trained)):
        return
    size = video_size(video)
    if other_aspect(size, (trained[0], trained[1])):
        logger.warning(
            "%s: %s is %dx%d but the detector was trained on %dx%d frames (another aspect "
            "ratio: another camera, or turned?): it sees these frames squashed; film with "
            "the training video's camera, held the same way",
            detector,
            video,
            *size,
            *trained,
        )


def _ray_took_a_file(argv: Sequence[str]) -> str | None:
    """The error for ``--ray TASK.yaml``: argparse gives the file to ``--ray`` as its
    optional address (then misses the task, or runs without it); None when no file follows."""
    for flag, value in zip(argv[:-1], argv[1:], strict=True):
        if flag == "--ray" and Path(value).suffix.lower() in (".yaml", ".yml", ".json"):
            return (
                f"--ray took '{value}' as the Ray address: put --ray after the task files, "
                f"or write --ray=ADDRESS"
            )
    return None


def _ray_options(args: argparse.Namespace):  # -> lfd_nemo.ray_backend.RayOptions | None
    """`--ray [ADDRESS]` and its settings; None without `--ray` (Ray is then not imported)."""
    if args.ray is None:
        return None
    from lfd_nemo.ray_backend import RayOptions

    address = None if args.ray == _LOCAL_RAY else args.ray
    return RayOptions(
        address=address,
        cpus=args.ray_cpus,
        videos=getattr(args, "ray_videos", "auto"),
        retries=getattr(args, "ray_retries", 3),
        actors=getattr(args, "ray_actors", None),
    )


def _object_bars(quiet: bool):  # -> lfd_nemo.pipeline.ExtractProgress
    """`extract`'s progress: one tqdm bar per object (several at once when jobs run on Ray)."""
    from tqdm import tqdm

    from lfd_nemo.pipeline import ExtractProgress

    class Bars(ExtractProgress):
        def __init__(self) -> None:
            self.bars: dict[str, tqdm] = {}

        def object_start(self, name: str, index: int, total: int, cached: bool) -> None:
            if quiet:
                return
            desc = f"[{index + 1}/{total}] {name}"
            self.bars[name] = tqdm(
                total=1 if cached else None, desc=desc, unit="step", leave=True, dynamic_ncols=True
            )

        def train_step(self, name: str, step: int, total: int, losses: dict[str, float]) -> None:
            bar = self.bars.get(name)
            if bar is None:
                return
            bar.total, bar.n = total, step
            if step % 5 == 0 or step == total:
                bar.set_postfix(loss=f"{losses.get('total', float('nan')):.3f}", refresh=False)
                bar.refresh()

        def object_done(self, name: str, status: str, seconds: float) -> None:
            bar = self.bars.pop(name, None)
            if bar is None:
                return
            if status == "cached":
                bar.n = bar.total or 1
            elif status == "trained" and not bar.total:  # on Ray: no per-step progress
                bar.total = bar.n = 1
            bar.set_postfix_str(f"{status} ({seconds:.1f} s)", refresh=False)
            bar.close()

        def stage(self, message: str) -> None:
            logger.info("%s", message)

        def close(self) -> None:
            for bar in self.bars.values():
                bar.close()
            self.bars.clear()

    return Bars()


def _cmd_extract(args: argparse.Namespace) -> int:
    from tqdm.contrib.logging import logging_redirect_tqdm

    from lfd_nemo.config import TaskConfig
    from lfd_nemo.pipeline import ExtractError, extract_tasks

    ray = _ray_options(args)
    if len(args.task) > 1 and args.out is not None:
        raise InputError(
            f"--out names one task's output folder, but {len(args.task)} tasks were given: "
            f"leave --out out (each task writes out/<name>/)"
        )
    tasks = [TaskConfig.load(t) for t in args.task]  # every input checked before training
    if args.spawn:
        from lfd_nemo.viz import no_display

        if (why := no_display()) is not None:  # said before the training, and how after it
            logger.warning("--spawn: %s: the recording will be written, not opened", why)
    bars = _object_bars(args.quiet)
    redirect = logging_redirect_tqdm() if not args.quiet else contextlib.nullcontext()
    try:
        with redirect:
            results = extract_tasks(
                tasks,
                [args.out] * len(tasks),
                cache_dir=args.cache_dir,
                retrain=args.retrain,
                progress=bars,
                ray=ray,
            )
    except ExtractError as err:
        for result in err.results:
            _print_summary(result)
        raise
    finally:
        bars.close()
    for result in results:
        _print_summary(result)
        logger.info(
            "wrote %s (detectors trained: %s; from the cache: %s) in %.1f s",
            result.out_dir,
            ", ".join(result.trained) or "none",
            ", ".join(result.cached) or "none",
            result.seconds,
        )
    if args.spawn and "recording" in results[-1].paths:
        from lfd_nemo.viz import open_viewer

        open_viewer(results[-1].paths["recording"])
    return 0


def _print_summary(result: ExtractResult) -> None:
    """The summary table of a finished extract on stdout; a stdout that cannot take it (a
    full disk, ``> /dev/full``) is one line naming stdout and where the table is kept."""
    from lfd_nemo.fileio import OutputError
    from lfd_nemo.pipeline import summary_table

    try:
        print(summary_table(result.goal), flush=True)
    except BrokenPipeError:
        raise
    except OSError as err:
        _silence_stdout()
        raise OutputError(
            f"cannot write the summary table to standard output: {describe_os_error(err)}; "
            f"the outputs are written, the table is in {result.out_dir / 'summary.md'}"
        ) from None


def _cmd_reward(args: argparse.Namespace) -> int:
    from lfd_nemo.fileio import check_output, metadata_path, remove_stale_temps
    from lfd_nemo.reward import RewardFunction
    from lfd_nemo.streams import reward_chunks

    _stdout_open(args.output)
    rf = RewardFunction.from_spec(args.spec, backend=args.backend, graph=args.graph)
    if args.output is not None:
        inputs = [args.spec, args.video, *([rf.graph.path] if rf.graph is not None else [])]
        for rel in rf.spec.detectors.values():
            det = args.spec.parent / rel
            inputs += [det, metadata_path(det)]
        check_output(args.output, inputs=inputs)
        remove_stale_temps(args.output.parent)  # a killed run's half-written file
    n = 0
    chunks = _started(reward_chunks(rf, args.video))
    _say_self_checks(args.spec, rf.spec.detectors)  # after the input checks
    with _csv_sink(args.output) as write:
        write(",".join(["frame", "reward", *[f"term_{k}" for k in rf.objects], "success"]))
        for res in chunks:
            for i in range(len(res.reward)):
                terms = [f"{res.terms[k][i]:.6f}" for k in rf.objects]
                write(",".join([str(n), f"{res.reward[i]:.6f}", *terms, str(int(res.success[i]))]))
                n += 1
    if args.output is not None:
        logger.info("wrote the reward of %d frames to %s", n, args.output)
    return 0


def _say_self_checks(spec: Path, detectors: dict[str, str]) -> None:
    """A warning per detector of the reward spec that failed its motion self-check: the
    rewards come from its locations."""
    from lfd_nemo.agreement import detector_notes

    for name, note in detector_notes(spec, detectors).items():
        logger.warning("%s: %s", spec.parent / detectors[name], note)


def _cmd_label(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from lfd_nemo.fileio import check_folder, check_output, metadata_path, remove_stale_temps
    from lfd_nemo.label import DEFAULT_OUTPUT, label_dataset, remove_parts, write_labelled_copy
    from lfd_nemo.lerobot import LeRobotDataset
    from lfd_nemo.reward import RewardFunction

    ray = _ray_options(args)
    rf = RewardFunction.from_spec(args.spec, backend=args.backend)
    ds = LeRobotDataset.open(args.dataset)
    episodes = ds.episodes(args.camera, args.episodes)  # bad camera / episode: exit 2 now
    output = args.output if args.output is not None else ds.root / DEFAULT_OUTPUT
    # the dataset's own folders are inputs: a sidecar may sit at its root, not among its files
    own = [ds.root / d for d in ("meta", "data", "videos", "images")]
    inputs = [args.spec, *own, *sorted({ep.video for ep in episodes})]
    for rel in rf.spec.detectors.values():
        det = args.spec.parent / rel
        inputs += [det, metadata_path(det)]
    if rf.graph is not None:
        inputs.append(rf.graph.path)
    if args.into_dataset is not None:  # first: check_output below creates -o's folder
        _check_into_dataset(args.into_dataset, args.episodes, ds.root, output)
        # before labelling, not after: a read-only folder. It creates nothing, so that a
        # refusal here or by check_output below leaves no folder behind
        check_folder(args.into_dataset.parent, what="--into-dataset folder", create=False)
    check_output(output, inputs=inputs, what="reward parquet")
    remove_stale_temps(output.parent)  # a killed run's half-written file
    _say_self_checks(args.spec, rf.spec.detectors)
    bar = tqdm(total=0, unit="frame", desc="label", disable=args.quiet, dynamic_ncols=True)

    def start(total: int) -> None:
        bar.total = total
        bar.refresh()

    try:
        result = label_dataset(
            args.spec,
            ds.root,
            args.camera,
            output,
            episodes=args.episodes,
            batch=args.batch,
            rf=rf,
            on_start=start,
            on_frames=bar.update,
            keep_parts=args.into_dataset is not None,  # until the copy is written
            ray=ray,
        )
    finally:
        bar.close()
    kept = f" ({result.resumed} already labelled by an earlier run)" if result.resumed else ""
    logger.info(
        "wrote the reward of %d frames, %d episodes%s to %s",
        result.frames,
        result.episodes,
        kept,
        result.output,
    )
    if args.into_dataset is not None:
        write_labelled_copy(ds.root, result.output, args.into_dataset)
        remove_parts(result.output)
        logger.info("wrote the dataset copy with next.reward/next.success to %s", args.into_dataset)
    return 0


def _check_into_dataset(copy: Path, episodes: list[int] | None, root: Path, output: Path) -> None:
    """Raise `InputError`, before anything is written, when ``label --into-dataset`` cannot
    make its copy: episodes left out, a folder that exists or lies inside the dataset, or
    the reward parquet (`output`) inside the copy's folder-to-be."""
    if episodes is not None:
        raise InputError("--into-dataset needs every episode labelled: drop --episodes")
    if copy.exists():
        raise InputError(f"--into-dataset '{copy}' exists: give a new folder for the copy")
    if copy.resolve().is_relative_to(root):
        raise InputError(
            f"--into-dataset '{copy}' lies inside the dataset: choose a folder outside it"
        )
    if output.resolve().is_relative_to(copy.resolve()):
        raise InputError(
            f"-o '{output}' lies inside --into-dataset '{copy}', which must be a new folder: "
            f"put the reward parquet elsewhere, or leave -o out"
        )


def _path(text: str) -> Path:
    """A path argument; an empty one (``-o ""``, which `Path` reads as ``.``) is a usage error."""
    if not text.strip():
        raise argparse.ArgumentTypeError("an empty path: give a file or folder name")
    return Path(text)


def _file_path(text: str) -> Path:
    """A file or folder output that cannot be standard output: ``-`` is a usage error (it
    made a file or folder named '-')."""
    if text == "-":
        raise argparse.ArgumentTypeError(
            "'-' (standard output) is not possible: this writes files; give a path "
            "(./- for a file named '-')"
        )
    return _path(text)


def _csv_path(text: str) -> Path | None:
    """A CSV output argument: ``-`` is standard output, as without ``-o``."""
    return None if text == "-" else _path(text)


def _stdout_open(output: Path | None) -> None:
    """Raise `InputError` before any work when CSV rows would go to a closed stdout
    (``>&-``: Python then has no ``sys.stdout`` to write to)."""
    if output is None and sys.stdout is None:
        raise InputError(
            "standard output is closed: give -o FILE.csv, or redirect it (e.g. > rows.csv)"
        )


def _count(text: str, least: int) -> int:
    try:
        value: int | None = int(text)
    except ValueError:
        value = None
    if value is None or value < least:
        raise argparse.ArgumentTypeError(f"'{text}' is not an integer >= {least}")
    return value


def _positive_int(text: str) -> int:
    """``"32"`` -> 32; 0, negatives and non-integers are usage errors (argparse type)."""
    return _count(text, 1)


def _non_negative_int(text: str) -> int:
    """``"0"`` -> 0; negatives and non-integers are usage errors (argparse type)."""
    return _count(text, 0)


def _episode_list(text: str) -> list[int]:
    """``"0,1,5"`` -> ``[0, 1, 5]`` (argparse type)."""
    try:
        out = [int(t) for t in text.split(",") if t.strip()]
    except ValueError:
        out = []
    if not out or any(e < 0 for e in out):
        raise argparse.ArgumentTypeError(f"'{text}' is not a list of episode indices like 0,1,2")
    return out


def _cmd_export(args: argparse.Namespace) -> int:
    from lfd_nemo.export import export

    done = export(args.source, args.output)  # says "exporting" once its inputs are checked
    logger.info("wrote %s graph of %s to %s", done.kind, ", ".join(done.objects), done.path)
    return 0


def _cmd_render_demos(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from lfd_nemo.sim.dataset import VideoJob, render_demos, select_jobs

    jobs = select_jobs(args.only)  # InputError on an unknown name, before any rendering
    bar = tqdm(total=0, unit="frame", disable=args.quiet, dynamic_ncols=True)

    def on_video(job: VideoJob) -> None:
        bar.set_description(job.name)

    try:
        paths = render_demos(
            args.dir,
            base_seed=args.seed,
            only=args.only,
            ground_truth_only=args.ground_truth_only,
            on_video=on_video,
            on_frame=lambda n: bar.update(1),
        )
    finally:
        bar.close()
    what = "ground truth" if args.ground_truth_only else "videos + ground truth"
    logger.info("rendered %d of %d %s into %s", len(paths), len(jobs), what, args.dir)
    return 0


# --------------------------------------------------------------------------------------------
# parser


_LOCAL_RAY = "local"  # `--ray` without an address


def _ray_arguments(p: argparse.ArgumentParser, job: str) -> None:
    p.add_argument(
        "--ray",
        nargs="?",
        const=_LOCAL_RAY,
        metavar="ADDRESS",
        help="run on Ray (pip install 'lfd-nemo[ray]'): a cluster's address (auto, "
        "ray://head:10001), or none for a local Ray instance (or $RAY_ADDRESS)",
    )
    p.add_argument(
        "--ray-cpus",
        type=int,
        default=1,
        metavar="N",
        help=f"CPUs and torch threads per {job} on Ray (default 1)",
    )


def build_parser() -> argparse.ArgumentParser:
    """The `lfd-nemo` command line: ``--version``, ``-v``/``-q`` (before or after the
    command), and one subcommand from each ``_add_<command>`` below."""
    parser = _Parser(
        prog="lfd-nemo",
        description="Learn object detectors from motion (NEMO) and task goals from demonstrations.",
    )
    parser.add_argument("--version", action="version", version=f"lfd-nemo {__version__}")
    verbose = {"action": "store_true", "help": "log debug messages, other libraries' too"}
    quiet = {"action": "store_true", "help": "no progress bars, warnings only"}
    parser.add_argument("-v", "--verbose", **verbose)
    parser.add_argument("-q", "--quiet", **quiet)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    # -v and -q after the command too (`lfd-nemo extract task.yaml -q`); SUPPRESS: not given
    # there, the value before the command stands
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("-v", "--verbose", default=argparse.SUPPRESS, **verbose)
    common.add_argument("-q", "--quiet", default=argparse.SUPPRESS, **quiet)

    def command(name: str, help: str) -> argparse.ArgumentParser:
        return sub.add_parser(name, help=help, parents=[common])

    _add_train(command)
    _add_detect(command)
    _add_extract(command)
    _add_reward(command)
    _add_label(command)
    _add_export(command)
    _add_render_demos(command)
    return parser


def _add_train(command: Callable[..., argparse.ArgumentParser]) -> None:
    """Adds `lfd-nemo train`: one detector from a positive video and negative videos."""
    p = command("train", help="train a detector from a positive and negative videos")
    p.add_argument(
        "--positive",
        required=True,
        type=_path,
        metavar="VIDEO",
        help="video of the object being moved around",
    )
    p.add_argument(
        "--negative",
        required=True,
        type=_path,
        action="append",
        metavar="VIDEO",
        help="video of the same scene without the object (repeatable)",
    )
    p.add_argument(
        "-o",
        "--output",
        required=True,
        type=_file_path,
        metavar="DET.pt",
        help="where to write the detector (DET.pt + DET.json)",
    )
    p.add_argument("--name", help="object name stored in the detector")
    p.add_argument(
        "--keep-interrupted",
        action="store_true",
        help="on Ctrl-C, still write the best model so far (default: write nothing)",
    )
    p.add_argument("--steps", type=int, help="steps of the surviving run (config 'steps')")
    p.add_argument("--seed", type=int, help="random seed (config 'seed')")
    p.add_argument(
        "--time-budget",
        type=float,
        metavar="SECONDS",
        help="wall-clock cap on training (config 'time_budget')",
    )
    p.add_argument("--restarts", type=int, help="random restarts (config 'restarts')")
    p.add_argument("--height", type=int, help="network input height, px (config 'height')")
    p.add_argument(
        "--precision",
        choices=("auto", "bf16", "fp32"),
        help="bf16 autocast where supported, or fp32 (config 'precision')",
    )
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="any other key of the training config, e.g. --set w_presence=5 (repeatable); "
        "the keys and their defaults: lfd_nemo/train_config.py, or any wrong key's error",
    )
    p.set_defaults(func=_cmd_train)


def _add_detect(command: Callable[..., argparse.ArgumentParser]) -> None:
    """Adds `lfd-nemo detect`: a detector on every frame of a video, as CSV."""
    p = command("detect", help="run a detector on every frame of a video (CSV)")
    p.add_argument("detector", type=_path, metavar="DET.pt")
    p.add_argument("video", type=_path, metavar="VIDEO")
    p.add_argument(
        "-o",
        "--output",
        type=_csv_path,
        metavar="CSV",
        help="CSV file (frame,x,y,confidence,present,x0,y0,x1,y1); default or '-': stdout",
    )
    p.set_defaults(func=_cmd_detect)


def _add_extract(command: Callable[..., argparse.ArgumentParser]) -> None:
    """Adds `lfd-nemo extract`: tasks' goals, rewards and recordings."""
    p = command("extract", help="from demonstrations to goal spec, reward and recording")
    p.add_argument(
        "task",
        type=_path,
        nargs="+",
        metavar="TASK.yaml",
        help="one or more tasks; tasks over the same objects train each detector once",
    )
    p.add_argument(
        "--out",
        type=_file_path,
        metavar="DIR",
        help="output folder (default out/<name>/; one task)",
    )
    p.add_argument(
        "--cache-dir",
        type=_path,
        metavar="DIR",
        help="detector cache (default $LFD_NEMO_CACHE or ~/.cache/lfd-nemo)",
    )
    p.add_argument("--retrain", action="store_true", help="train every detector again")
    p.add_argument("--spawn", action="store_true", help="open the Rerun viewer on the result")
    _ray_arguments(p, "detector job")
    p.add_argument(
        "--ray-videos",
        choices=("auto", "path", "store"),
        default="auto",
        help="videos reach the Ray workers by path (shared storage) or through Ray's object "
        "store; auto: path when the cluster is this machine (default)",
    )
    p.add_argument(
        "--ray-retries",
        type=int,
        default=3,
        metavar="N",
        help="runs again a detector job whose worker died, up to N times (default 3)",
    )
    p.set_defaults(func=_cmd_extract)


def _add_reward(command: Callable[..., argparse.ArgumentParser]) -> None:
    """Adds `lfd-nemo reward`: the learned reward of every frame of a video, as CSV."""
    p = command("reward", help="the learned reward of every frame of a video (CSV)")
    p.add_argument("spec", type=_path, metavar="reward.json")
    p.add_argument("video", type=_path, metavar="VIDEO")
    p.add_argument("-o", "--output", type=_csv_path, metavar="CSV", help="default or '-': stdout")
    p.add_argument(
        "--backend",
        choices=("torch", "onnx"),
        default="torch",
        help="run the detectors with torch (default) or their exported graph with onnxruntime",
    )
    p.add_argument(
        "--graph",
        type=_path,
        metavar="reward.onnx",
        help="the onnx backend's graph (default: the spec's name with .onnx)",
    )
    p.set_defaults(func=_cmd_reward)


def _add_label(command: Callable[..., argparse.ArgumentParser]) -> None:
    """Adds `lfd-nemo label`: the reward of every frame of a LeRobot dataset."""
    p = command("label", help="the reward of every frame of a LeRobot dataset (sidecar parquet)")
    p.add_argument("spec", type=_path, metavar="reward.json")
    p.add_argument(
        "dataset", type=_path, metavar="DATASET", help="LeRobot dataset root (v2.1/v3.0)"
    )
    p.add_argument(
        "--camera", required=True, metavar="KEY", help="video feature, e.g. observation.images.top"
    )
    p.add_argument(
        "-o",
        "--output",
        type=_file_path,
        metavar="FILE.parquet",
        help="sidecar parquet (index, episode_index, frame_index, reward, success, term_<object>); "
        "default DATASET/lfd_nemo_rewards.parquet",
    )
    p.add_argument(
        "--episodes", type=_episode_list, metavar="0,1,2", help="only these episodes (default all)"
    )
    p.add_argument(
        "--batch",
        type=_positive_int,
        default=32,
        metavar="N",
        help="frames decoded at a time (default 32)",
    )
    p.add_argument(
        "--into-dataset",
        type=_path,
        metavar="OUT",
        help="also write a copy of the dataset with next.reward/next.success/next.done columns",
    )
    p.add_argument(
        "--backend",
        choices=("torch", "onnx"),
        default="torch",
        help="run the detectors with torch (default) or the reward's exported graph "
        "(lfd-nemo export reward.json -o reward.onnx) with onnxruntime",
    )
    _ray_arguments(p, "labelling actor")
    p.add_argument(
        "--ray-actors",
        type=int,
        metavar="N",
        help="labelling actors (default: the cluster's CPUs / --ray-cpus, one per episode at most)",
    )
    p.set_defaults(func=_cmd_label)


def _add_export(command: Callable[..., argparse.ArgumentParser]) -> None:
    """Adds `lfd-nemo export`: a detector or a reward's detectors as an ONNX graph."""
    p = command("export", help="a detector or a reward's detectors as an ONNX graph (onnxruntime)")
    p.add_argument("source", type=_path, metavar="DET.pt|reward.json")
    p.add_argument("-o", "--output", required=True, type=_file_path, metavar="OUT.onnx")
    p.set_defaults(func=_cmd_export)


def _add_render_demos(command: Callable[..., argparse.ArgumentParser]) -> None:
    """Adds `lfd-nemo render-demos`: the bundled demo videos, rendered again."""
    p = command("render-demos", help="re-render the bundled demo videos (MuJoCo)")
    p.add_argument(
        "dir",
        type=_path,
        nargs="?",
        default=Path("demos"),
        metavar="DIR",
        help="output folder (default: demos)",
    )
    p.add_argument(
        "--only",
        action="append",
        metavar="NAME",
        help="render only this video or folder, e.g. cow_top/demo_01, bin (repeatable)",
    )
    p.add_argument(
        "--seed",
        type=_non_negative_int,
        default=0,
        help="base seed; video k gets seed*1000+k (default 0, the bundled data)",
    )
    p.add_argument(
        "--ground-truth-only",
        action="store_true",
        help="write only the ground-truth JSON (no RGB rendering or encoding; fast)",
    )
    p.set_defaults(func=_cmd_render_demos)


def _ours_or_a_warning(record: logging.LogRecord) -> bool:
    """lfd-nemo's own messages, and other libraries' warnings and errors."""
    return record.levelno >= logging.WARNING or record.name.split(".")[0] == "lfd_nemo"


def _setup_logging(verbose: bool, quiet: bool) -> None:
    """lfd-nemo's messages at INFO (WARNING with -q); other libraries' INFO only with -v (the
    ONNX exporter's optimiser logs some 30 lines of it per graph)."""
    level = logging.DEBUG if verbose else logging.WARNING if quiet else logging.INFO
    root = logging.getLogger()
    before = list(root.handlers)
    logging.basicConfig(level=level, format="%(message)s", stream=sys.stderr)
    for handler in root.handlers:
        if handler not in before and not verbose:  # the one basicConfig made, if it made one
            handler.addFilter(_ours_or_a_warning)


@contextlib.contextmanager
def _ffmpeg_quiet(quiet: bool) -> Iterator[None]:
    """FFmpeg's own lines ("moov atom not found") would come before the one-line error: off
    for the command unless -v or the user set ``OPENCV_FFMPEG_LOGLEVEL``, and unset after it
    (OpenCV reads it at its first open; the process's children inherit it while it is set)."""
    key = "OPENCV_FFMPEG_LOGLEVEL"
    if not quiet or key in os.environ:
        yield
        return
    os.environ[key] = "-8"  # AV_LOG_QUIET
    try:
        yield
    finally:
        os.environ.pop(key, None)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    if (taken := _ray_took_a_file(argv)) is not None:  # before argparse's two-line usage error
        print(f"lfd-nemo: error: {taken}", file=sys.stderr)
        return 2
    args = parser.parse_args(argv)
    _setup_logging(args.verbose, args.quiet)
    with _ffmpeg_quiet(not args.verbose):
        return _run(args)


def _run(args: argparse.Namespace) -> int:
    """`args.func`, its errors turned into exit codes and one line on stderr."""
    func: Callable[[argparse.Namespace], int] = args.func
    try:
        return func(args)
    except InputError as err:
        print(f"lfd-nemo: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        left = _INTERRUPTED.get(args.command, "stopped")
        if args.command in ("detect", "reward") and getattr(args, "output", "") is None:
            left = "the rows so far went to standard output"  # no -o: there is no file
        print(f"lfd-nemo: interrupted; {left}", file=sys.stderr)
        return 130
    except BrokenPipeError:  # stdout closed early, e.g. `lfd-nemo detect ... | head`
        _silence_stdout()
        return 141
    except OSError as err:
        if err.errno not in ENVIRONMENT_ERRNOS:
            raise  # a bug: the traceback helps
        where = f"'{err.filename}': " if err.filename else ""
        print(f"lfd-nemo: error: {where}{describe_os_error(err)}", file=sys.stderr)
        return 2
    except (MemoryError, RuntimeError) as err:
        if not _out_of_memory(err):
            raise  # a bug: the traceback helps
        kept = "; finished detectors are kept in the cache" if args.command == "extract" else ""
        print(f"lfd-nemo: error: {_OUT_OF_MEMORY}{kept}", file=sys.stderr)
        return 2


_OUT_OF_MEMORY = (
    "out of memory: free some (close other programs), or ask for less: a lower detector "
    "'height' or 'batch_size' to train, a smaller --batch to label"
)


def _out_of_memory(err: BaseException) -> bool:
    """Python's MemoryError, or torch's CPU allocator failing (a RuntimeError)."""
    return isinstance(err, MemoryError) or "can't allocate memory" in str(err)


# What Ctrl-C leaves behind, per command.
_INTERRUPTED = {
    "extract": (
        "finished detectors are kept in the cache; the output folder holds the previous "
        "result (or the new one, if it was complete)"
    ),
    "train": "no detector was written (--keep-interrupted writes the best model so far)",
    "detect": "no output was written",
    "reward": "no output was written",
    "label": "finished episodes are kept; run the same command again to finish",
    "export": "no graph was written",
    "render-demos": "finished videos are kept",
}


def _silence_stdout() -> None:
    """Point stdout at /dev/null so that Python's final flush does not fail a second time."""
    with contextlib.suppress(OSError, ValueError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())


if __name__ == "__main__":
    sys.exit(main())
