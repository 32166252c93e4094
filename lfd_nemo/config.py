"""Task YAML (schema 1) -> `TaskConfig`: paths resolved, globs expanded, everything validated.

The schema is fixed in docs/design.md::

    name: cow_top                  # required; [a-z0-9_-]+
    description: ...               # optional
    objects: {cow: ../demos/objects/cow.mp4, ...}   # required; name -> positive video
    negatives: [../demos/objects/hand_only.mp4]     # optional; videos without any object
    demonstrations: [../demos/cow_top/*.mp4]        # required; videos or glob patterns
      # ... and/or LeRobot datasets, every episode one demonstration:
      # - {lerobot: path/to/dataset, camera: observation.images.top, episodes: [0, 1]}
    relevance_px: 10               # optional
    detector: {}                   # optional; TrainConfig overrides

Relative paths are relative to the YAML file's folder. This is the only module that reads
YAML; every problem is an `InputError` with one line that names the key or path and the fix.
"""

from __future__ import annotations

import datetime
import glob
import logging
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from lfd_nemo.errors import InputError
from lfd_nemo.fileio import refuse_special_input
from lfd_nemo.spec import NAME_PATTERN

logger = logging.getLogger(__name__)

SCHEMA_VERSION = 1
_GLOB_CHARS = re.compile(r"[*?\[]")
_KEYS = (
    "schema",
    "name",
    "description",
    "objects",
    "negatives",
    "demonstrations",
    "relevance_px",
    "detector",
)
_REQUIRED = ("name", "objects", "demonstrations")
_LEROBOT_KEYS = ("lerobot", "camera", "episodes")


@dataclass(frozen=True)
class LeRobotDemos:
    """Demonstrations from a local LeRobot dataset: one per episode, one camera's frames.

    Attributes:
        dataset: The dataset root (holds ``meta/info.json``), absolute.
        camera: The video feature key, e.g. ``observation.images.top``.
        episodes: Episode indices to use, in this order; None: every episode.
        key: Where it was given in the task file, e.g. ``demonstrations[1]``.
    """

    dataset: Path  # LeRobot dataset root
    camera: str  # video feature key
    episodes: list[int] | None = None  # episode indices; None = all
    key: str = "demonstrations"  # the task-file key, named in errors


class _StrictLoader(yaml.SafeLoader):
    """PyYAML's safe loader, stricter where its YAML 1.1 rules surprise people.

    - A key given twice in one mapping is an error naming both lines (PyYAML silently keeps
      the last one: ``cow`` trained on the marker's video).
    - ``1e-3`` is a number, as in YAML 1.2 and JSON (YAML 1.1 needs a dot: ``1.0e-3``).
    """

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        seen: dict[Any, int] = {}
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                continue
            key = self.construct_object(key_node, deep=True)
            try:
                first = seen.get(key)
            except TypeError:  # an unhashable key: the base class reports it
                continue
            if first is not None:
                raise yaml.constructor.ConstructorError(
                    None,
                    None,
                    f"key {key!r} appears twice in one mapping (first on line {first}): keep one",
                    key_node.start_mark,
                )
            seen[key] = key_node.start_mark.line + 1
        return super().construct_mapping(node, deep=deep)


_StrictLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?[0-9][0-9_]*(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)


def load_yaml(text: str) -> Any:
    """Parse YAML with `_StrictLoader` (duplicate keys are errors; ``1e-3`` is a number).

    Raises:
        yaml.YAMLError: Invalid YAML; `yaml_error_line` formats it with its line number.
    """
    try:
        return yaml.load(text, Loader=_StrictLoader)  # noqa: S506 - a SafeLoader subclass
    except RecursionError:  # lists or mappings nested thousands deep
        raise yaml.YAMLError("nested too deeply to read") from None


def yaml_error_line(err: yaml.YAMLError) -> str:
    """``"line 3, column 7: mapping values are not allowed here"`` for a YAML error."""
    mark = getattr(err, "problem_mark", None) or getattr(err, "context_mark", None)
    problem = getattr(err, "problem", None) or str(err).strip().splitlines()[0]
    where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
    return f"{where}{problem}"


@dataclass(frozen=True)
class TaskConfig:
    """A validated task: which objects, which demonstrations, how to decide relevance.

    Attributes:
        name: Task name, ``[a-z0-9_-]+``; names the default output folder ``out/<name>/``.
        objects: Object name -> its positive video (absolute path), in YAML order.
        demonstrations: One video per demonstration (absolute paths, globs expanded, sorted
            within each pattern, duplicates removed).
        datasets: LeRobot datasets whose episodes are demonstrations too (after the videos).
        negatives: Extra videos that show none of the objects (absolute paths).
        description: Free text for humans.
        relevance_px: Mean motion (pixels of the original frame) that makes an object
            task-relevant (paper section IV-B uses 10).
        detector: Overrides of the training config (`lfd_nemo.train.TrainConfig` keys).
        source: The YAML file this task was read from, None when built from a dict.
    """

    name: str  # task name, [a-z0-9_-]+
    objects: dict[str, Path]  # object name -> positive video
    demonstrations: list[Path]  # one video per demonstration
    negatives: list[Path] = field(default_factory=list)  # videos with none of the objects
    description: str = ""  # free text
    relevance_px: float = 10.0  # px of mean first->last motion that makes an object relevant
    detector: dict[str, Any] = field(default_factory=dict)  # TrainConfig overrides
    source: Path | None = None  # the YAML file, if any
    datasets: list[LeRobotDemos] = field(default_factory=list)  # LeRobot episodes as demos

    @classmethod
    def load(cls, path: str | Path, *, check_videos: bool = True) -> TaskConfig:
        """Read and validate a task YAML file.

        Args:
            path: The task file.
            check_videos: Open every video and decode its first frame, so that a bad video
                fails now rather than after minutes of training.

        Raises:
            InputError: Missing or unparsable file, unknown key, wrong type, bad name,
                missing video, empty glob, undecodable video.
        """
        p = Path(path)
        refuse_special_input(p, "task file")
        if not p.is_file():
            raise InputError(f"task file '{p}' not found: check the path")
        try:
            text = p.read_bytes().decode("utf-8")
        except OSError as err:
            raise InputError(f"task file '{p}' cannot be read: {err.strerror or err}") from None
        except UnicodeDecodeError:
            raise InputError(
                f"task file '{p}' is not UTF-8 text (binary, or saved as UTF-16?): save it as UTF-8"
            ) from None
        try:
            data = load_yaml(text)
        except yaml.YAMLError as err:
            raise InputError(
                f"task file '{p}' is not valid YAML ({yaml_error_line(err)}): fix its syntax"
            ) from None
        return cls.from_dict(data, base_dir=p.resolve().parent, source=p, check_videos=check_videos)

    @classmethod
    def from_dict(
        cls,
        data: Any,
        *,
        base_dir: str | Path = ".",
        source: str | Path | None = None,
        check_videos: bool = True,
    ) -> TaskConfig:
        """Validate a parsed task mapping (the YAML document).

        Args:
            data: The parsed YAML document.
            base_dir: Folder that relative paths are relative to.
            source: Where `data` came from, named in error messages.
            check_videos: See `load`.

        Raises:
            InputError: See `load`.
        """
        where = f"task file '{source}'" if source is not None else "task"
        base = Path(base_dir).resolve()
        if not isinstance(data, dict):
            raise InputError(f"{where} must be a YAML mapping with keys {', '.join(_REQUIRED)}")
        unknown = [k for k in data if k not in _KEYS]
        if unknown:
            raise InputError(
                f"{where}: unknown key '{unknown[0]}' at the top level: allowed keys are "
                f"{', '.join(_KEYS)}"
            )
        missing = [k for k in _REQUIRED if k not in data or data[k] is None]
        if missing:
            raise InputError(f"{where}: missing required key '{missing[0]}'")
        schema = data.get("schema", SCHEMA_VERSION)  # `true` is not 1 (design.md)
        if isinstance(schema, bool) or schema != SCHEMA_VERSION:
            raise InputError(
                f"{where}: 'schema' is {data['schema']!r} but this version reads schema "
                f"{SCHEMA_VERSION}: set 'schema: 1' or remove the key"
            )

        name = _check_name(data["name"], "name", where)
        description = data.get("description") or ""
        if not isinstance(description, str):
            raise InputError(f"{where}: 'description' must be a string, got {_kind(description)}")

        objects_raw = data["objects"]
        if not isinstance(objects_raw, dict) or not objects_raw:
            raise InputError(
                f"{where}: 'objects' must be a non-empty mapping of object name -> positive "
                f"video, got {_kind(objects_raw)}"
            )
        objects: dict[str, Path] = {}
        for obj, video in objects_raw.items():
            obj_name = _check_name(obj, "objects", where, is_key=True)
            objects[obj_name] = _one_path(video, f"objects.{obj_name}", base, where)

        negatives = _path_list(data.get("negatives"), "negatives", base, where, required=False)
        datasets: list[tuple[str, Any]] = []
        demos = _path_list(
            data["demonstrations"], "demonstrations", base, where, required=True, mappings=datasets
        )
        lerobot = [_lerobot_demos(k, v, base, where) for k, v in datasets]
        _check_datasets_once(lerobot, where)

        relevance = data.get("relevance_px", 10.0)
        if isinstance(relevance, bool) or not isinstance(relevance, (int, float)):
            raise InputError(
                f"{where}: 'relevance_px' must be a number of pixels, got {_kind(relevance)}"
            )
        if not math.isfinite(relevance):
            raise InputError(f"{where}: 'relevance_px' must be a finite number, got {relevance}")
        if not relevance >= 0:
            raise InputError(f"{where}: 'relevance_px' must be >= 0, got {relevance}")

        detector = data.get("detector")
        if detector is None:  # `detector:` with nothing after it
            detector = {}
        if not isinstance(detector, dict):
            raise InputError(
                f"{where}: 'detector' must be a mapping of training-config overrides (or {{}}), "
                f"got {_kind(detector)}"
            )
        _check_distinct(objects, negatives, where)
        task = cls(
            name=name,
            objects=objects,
            demonstrations=demos,
            negatives=negatives,
            description=description,
            relevance_px=float(relevance),
            detector=dict(detector),
            source=Path(source) if source is not None else None,
            datasets=lerobot,
        )
        task.train_config()  # unknown / wrongly typed detector keys fail here, before training
        if check_videos:
            task.check_videos()
        return task

    def negatives_for(self, obj: str) -> list[Path]:
        """The negative videos of one object: the other objects' positives, then `negatives`.

        Raises:
            KeyError: `obj` is not an object of this task.
        """
        if obj not in self.objects:
            raise KeyError(obj)
        others = [p for name, p in self.objects.items() if name != obj]
        return others + [p for p in self.negatives if p not in others]

    def train_config(self) -> Any:
        """The `lfd_nemo.train.TrainConfig` with this task's ``detector:`` overrides applied.

        Raises:
            InputError: An unknown or invalid override (named by TrainConfig.from_dict).
        """
        from lfd_nemo.train import TrainConfig  # heavy (torch): only when a task is used

        try:
            return TrainConfig.from_dict(self.detector)
        except InputError as err:
            where = f"task file '{self.source}'" if self.source is not None else "task"
            raise InputError(f"{where}, section 'detector': {err}") from None

    def videos(self) -> list[tuple[str, Path]]:
        """Every video of the task with the key it came from, e.g. ``("objects.cow", path)``."""
        out = [(f"objects.{k}", p) for k, p in self.objects.items()]
        out += [("negatives", p) for p in self.negatives]
        out += [("demonstrations", p) for p in self.demonstrations]
        return out

    def check_videos(self) -> None:
        """Open every video and decode one frame; of a demonstration that is a frame folder,
        every frame `extract` reads (both ends: `goals.FALLBACK_WINDOW` each), so that a bad
        one stops the run before training, not after.

        Raises:
            InputError: A video cannot be decoded; the message names its key and path.
        """
        from lfd_nemo.goals import FALLBACK_WINDOW
        from lfd_nemo.video import read_ends, video_size

        demo_size: tuple[tuple[int, int], Path] | None = None
        for key, path in self.videos():
            try:
                size = video_size(path)  # decodes the first frame only
                if key == "demonstrations" and path.is_dir():  # a few images: cheap
                    read_ends(path, FALLBACK_WINDOW)
            except InputError as err:
                raise InputError(f"'{key}': {err}") from None
            if key != "demonstrations":
                continue
            if demo_size is None:
                demo_size = (size, path)
            elif size != demo_size[0]:
                (w0, h0), first = demo_size
                raise InputError(
                    f"'demonstrations': '{path}' is {size[0]}x{size[1]} but '{first}' is "
                    f"{w0}x{h0}: record every demonstration at one size"
                )
        for src in self.datasets:
            size, where = _check_dataset(src)
            if demo_size is None:
                demo_size = (size, where)
            elif size != demo_size[0]:
                (w0, h0), first = demo_size
                raise InputError(
                    f"'{src.key}': '{where}' is {size[0]}x{size[1]} but '{first}' is "
                    f"{w0}x{h0}: record every demonstration at one size"
                )


def _check_dataset(src: LeRobotDemos) -> tuple[tuple[int, int], Path]:
    """``((width, height), video)`` of a LeRobot source, every episode's file decoded once."""
    from lfd_nemo.lerobot import LeRobotDataset

    try:
        return LeRobotDataset.open(src.dataset).probe(src.camera, src.episodes)
    except InputError as err:
        raise InputError(f"'{src.key}': {err}") from None


def _lerobot_demos(key: str, value: dict, base: Path, where: str) -> LeRobotDemos:
    """Validate one ``{lerobot: DIR, camera: KEY, episodes: [..]}`` demonstrations entry."""
    unknown = [k for k in value if k not in _LEROBOT_KEYS]
    if unknown:
        raise InputError(
            f"{where}: unknown key '{unknown[0]}' in '{key}': a LeRobot entry has keys "
            f"{', '.join(_LEROBOT_KEYS)}"
        )
    for req in ("lerobot", "camera"):
        if value.get(req) is None:
            raise InputError(
                f"{where}: '{key}' needs '{req}' (e.g. {{lerobot: path/to/dataset, camera: "
                f"observation.images.top}})"
            )
    raw = value["lerobot"]
    if not isinstance(raw, str) or not raw.strip():
        raise InputError(f"{where}: '{key}.lerobot' must be a dataset folder, got {_kind(raw)}")
    _printable_path(raw, f"{key}.lerobot", where)
    root = Path(raw).expanduser()
    root = Path(os.path.abspath(root if root.is_absolute() else base / root))
    if not root.exists():
        raise InputError(
            f"{where}: '{key}.lerobot' dataset '{raw}' not found (resolved to '{root}'): check "
            f"the path, which is relative to the task file's folder"
        )
    if not root.is_dir():
        raise InputError(
            f"{where}: '{key}.lerobot' '{value['lerobot']}' is not a folder: give a LeRobot "
            f"dataset root (the folder that holds meta/info.json)"
        )
    camera = value["camera"]
    if not isinstance(camera, str) or not camera.strip():
        raise InputError(f"{where}: '{key}.camera' must be a camera key, got {_kind(camera)}")
    episodes = value.get("episodes")
    if episodes is not None:
        ok = (
            isinstance(episodes, list)
            and episodes
            and all(isinstance(e, int) and not isinstance(e, bool) and e >= 0 for e in episodes)
        )
        if not ok:
            raise InputError(
                f"{where}: '{key}.episodes' must be a non-empty list of episode indices "
                f"(integers >= 0), got {_kind(episodes)}"
            )
        if len(set(episodes)) != len(episodes):
            raise InputError(f"{where}: '{key}.episodes' lists an episode twice: keep one")
        episodes = [int(e) for e in episodes]
    return LeRobotDemos(dataset=root, camera=camera, episodes=episodes, key=key)


def _check_datasets_once(datasets: list[LeRobotDemos], where: str) -> None:
    """A LeRobot dataset's camera is listed once: twice, its episodes would count twice in
    the goal's mean and spread (video paths listed twice are kept once, `_path_list`)."""
    first: dict[tuple[str, str], str] = {}
    for d in datasets:
        at = (os.path.realpath(d.dataset), d.camera)
        if at in first:
            raise InputError(
                f"{where}: '{d.key}' lists the LeRobot dataset '{d.dataset}' (camera "
                f"'{d.camera}') that '{first[at]}' lists already: list it once, with the "
                f"episodes to use in 'episodes'"
            )
        first[at] = d.key


def _check_distinct(objects: dict[str, Path], negatives: list[Path], where: str) -> None:
    """Each object's positive video is its own: not another object's, not a negative (by
    the file a path leads to: a symbolic link to an object's video is that video)."""
    owner: dict[str, str] = {}
    for name, path in objects.items():
        p = os.path.realpath(path)
        if p in owner:
            raise InputError(
                f"{where}: objects '{owner[p]}' and '{name}' have the same video '{path}': "
                f"give each object a video of it moving"
            )
        owner[p] = name
    for i, path in enumerate(negatives):
        p = os.path.realpath(path)
        if p in owner:
            raise InputError(
                f"{where}: 'negatives[{i}]' is the positive video of object '{owner[p]}': a "
                f"negative video must not show the object"
            )


def _kind(value: Any) -> str:
    return (
        f"{type(value).__name__} {value!r}"
        if not isinstance(value, (dict, list))
        else type(value).__name__
    )


def _yaml_scalar(value: Any) -> str | None:
    """What YAML made of an unquoted name that is not text, or None for text (and for
    values that are no scalar at all)."""
    if isinstance(value, bool):
        return "a boolean (YAML reads yes, no, on, off, true and false so)"
    if isinstance(value, (int, float)):
        return "a number"
    if isinstance(value, datetime.date):  # a datetime too
        return "a date"
    return None


def _check_name(value: Any, key: str, where: str, *, is_key: bool = False) -> str:
    read_as = _yaml_scalar(value)
    if read_as:  # YAML read 123, 2024-01-01 or no as a number, a date, a boolean
        # YAML's value, not the text written (017 reads as 15): named as what YAML made of it
        shown = str(value).lower() if isinstance(value, bool) else str(value)
        what = f"an object name in '{key}'" if is_key else f"'{key}'"
        raise InputError(
            f"{where}: {what} is not text: YAML reads it as {read_as} ({shown}); write the "
            f"name in quotes, with lowercase letters, digits, '_' and '-'"
        )
    what = f"object name {value!r} in '{key}'" if is_key else f"'{key}' {value!r}"
    if not isinstance(value, str) or not NAME_PATTERN.fullmatch(value):
        raise InputError(
            f"{where}: {what} is not a valid name: use lowercase letters, digits, '_' and '-'"
        )
    return value


_CONTROL = re.compile(r"[\x00-\x1f\x7f]")


def _printable_path(value: str, key: str, where: str) -> None:
    """Refuse a path with a control character (a NUL, which no file name can hold, a line
    break that would split the one-line error): almost surely a stray escape in the YAML."""
    if _CONTROL.search(value):
        raise InputError(
            f"{where}: '{key}' {value!r} contains a control character "
            f"({_CONTROL.search(value).group()!r}): remove it (in YAML, inside double quotes, "
            f"a backslash starts an escape; use single quotes or '/')"
        )


def _one_path(value: Any, key: str, base: Path, where: str) -> Path:
    if not isinstance(value, str) or not value.strip():
        raise InputError(f"{where}: '{key}' must be a video path (a string), got {_kind(value)}")
    _printable_path(value, key, where)
    p = Path(value).expanduser()
    p = Path(os.path.abspath(p if p.is_absolute() else base / p))  # normalises "../"
    refuse_special_input(p, f"{where}: '{key}' video", folder_ok=True)
    if not p.exists():
        raise InputError(
            f"{where}: '{key}' video '{value}' not found (resolved to '{p}'): check the path, "
            f"which is relative to the task file's folder"
        )
    return p


def _path_list(
    value: Any,
    key: str,
    base: Path,
    where: str,
    *,
    required: bool,
    mappings: list[tuple[str, Any]] | None = None,
) -> list[Path]:
    """Paths and globs of a list key, expanded; with `mappings`, mapping items (LeRobot
    datasets) are appended there as ``(item key, mapping)`` instead."""
    if value is None:
        value = []
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list):
        raise InputError(
            f"{where}: '{key}' must be a list of video paths or globs, got {_kind(value)}"
        )
    out: list[Path] = []
    for i, item in enumerate(value):
        item_key = f"{key}[{i}]"
        if mappings is not None and isinstance(item, dict):
            mappings.append((item_key, item))
            continue
        if not isinstance(item, str) or not item.strip():
            raise InputError(
                f"{where}: '{item_key}' must be a video path or glob"
                + (" (or a {lerobot: DIR, camera: KEY} mapping)" if mappings is not None else "")
                + f", got {_kind(item)}"
            )
        _printable_path(item, item_key, where)
        literal = Path(item).expanduser()
        literal = literal if literal.is_absolute() else base / literal
        if _GLOB_CHARS.search(item) and not literal.exists():  # an existing path is literal
            pattern = item if Path(item).expanduser().is_absolute() else str(base / item)
            # The task file's folder is a path, not a pattern, even if it contains '[' or '*'.
            escaped = (
                str(Path(item).expanduser())
                if Path(item).expanduser().is_absolute()
                else str(Path(glob.escape(str(base))) / item)
            )
            found = glob.glob(escaped)
            matches = sorted(Path(os.path.abspath(m)) for m in found)
            # A frame folder's own frames are not videos; a glob selects files or folders.
            matches = [m for m in matches if m.is_file() or m.is_dir()]
            if not matches:
                raise InputError(
                    f"{where}: '{item_key}' glob '{item}' matches no files (searched "
                    f"'{pattern}'): check the pattern, which is relative to the task file's folder"
                )
            paths = matches
        else:
            paths = [_one_path(item, item_key, base, where)]
        out.extend(p for p in paths if p not in out)
    if required and not out and not mappings:
        raise InputError(f"{where}: '{key}' is empty: list at least one video")
    return out
