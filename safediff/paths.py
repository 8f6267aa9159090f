"""Where safediff reads its models and writes its outputs, and the checks that run before any work.

- Pretrained models ship inside the package, `safediff/checkpoints/<preset>/<robot>/`, so they
  are found from any working directory and in a non-editable install. They are read-only to
  every command. `SAFEDIFF_CHECKPOINTS` names another folder of the same shape (one folder per
  robot) to use instead; a command's `--checkpoints` (a folder of the same shape) wins over
  both, `--preset P` reads what `safediff train --preset P` wrote (`runs/P/<robot>/`), and
  `evaluate --models` names one robot's folder.
- What users make goes under `runs/` of the working directory by default (trained models,
  demo videos, reproductions) and datasets under `data/`: never into the committed artefacts.
- Every output path is checked before the work that produces it starts, so a bad path costs
  seconds, not a finished evaluation: a folder where a file is wanted, a file where a folder
  is wanted, a location that cannot be written, or a file that exists and may not be replaced.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Iterable

from safediff.config import TRAJECTORY_MODELS

CHECKPOINTS_VARIABLE = "SAFEDIFF_CHECKPOINTS"
SHIPPED_CHECKPOINTS = Path(__file__).resolve().parent / "checkpoints"
SHIPPED_PRESET = "cpu"  # the preset whose models ship with the package
READ_ONLY_MARKER = "READ-ONLY"  # a folder holding this file, and all below it, is never written
RUNS_FOLDER = Path("runs")
DATA_FOLDER = Path("data")


def default_data(robot: str, preset_name: str) -> Path:
    return DATA_FOLDER / f"{robot}-{preset_name}.npz"


def trained_root(preset_name: str) -> Path:
    """The folder of robot folders that `safediff train --preset <preset_name>` writes into."""
    return RUNS_FOLDER / preset_name


def default_training_folder(robot: str, preset_name: str) -> Path:
    """Where `safediff train` writes by default; `--preset` (or `evaluate --models`) reads it back."""
    return trained_root(preset_name) / robot


def checkpoint_root(root: str | Path | None = None, preset: str | None = None) -> Path:
    """The folder holding one checkpoint folder per robot: `root` if given, else what `safediff train
    --preset <preset>` wrote where a preset is given, else `$SAFEDIFF_CHECKPOINTS`, else the models
    shipped with the package. One robot's own folder is refused there: every command's `--checkpoints`
    means the folder of robot folders."""
    if root is not None and preset is not None:
        raise ValueError("--checkpoints and --preset both name where the models are: give one")
    if preset is not None:
        return _existing_folder(
            trained_root(preset), f"folder of the {preset!r} preset's models", f"given as --preset {preset}"
        )
    if root is not None:
        folder = _existing_folder(Path(root), "checkpoint folder", "given on the command line")
        _refuse_one_robot(folder, f"pass the folder that holds it (--checkpoints {folder.parent})")
        return folder
    if os.environ.get(CHECKPOINTS_VARIABLE):
        folder = _existing_folder(
            Path(os.environ[CHECKPOINTS_VARIABLE]), "checkpoint folder", f"from ${CHECKPOINTS_VARIABLE}"
        )
        _refuse_one_robot(folder, f"set ${CHECKPOINTS_VARIABLE} to the folder that holds it ({folder.parent})")
        return folder
    return _existing_folder(
        SHIPPED_CHECKPOINTS / SHIPPED_PRESET, "shipped checkpoint folder", "inside the installed package"
    )


def robot_checkpoints(
    robot: str, folder: str | Path | None = None, root: str | Path | None = None, preset: str | None = None
) -> Path:
    """A robot's checkpoint folder: `folder` itself (`--models`), else `<checkpoint_root(root, preset)>/<robot>`."""
    if folder is not None:
        return _existing_folder(Path(folder), "checkpoint folder", "given as --models")
    if root is not None:
        _refuse_one_robot(Path(root), f"pass --models {root}")
    return _existing_folder(
        checkpoint_root(root, preset) / robot, f"checkpoint folder for {robot!r}", "", _trained_here(robot)
    )


def _trained_here(robot: str) -> str:
    """Where in the working folder `safediff train` has written models of `robot`, as advice."""
    found = sorted(folder for folder in RUNS_FOLDER.glob(f"*/{robot}") if any(folder.glob("*.pt")))
    if not found:
        return f"; train its models with `safediff train diffusion --robot {robot} --preset P` (and value, ...)"
    return "; models of it trained here: " + ", ".join(f"{f} (--preset {f.parent.name})" for f in found)


def train_command(kind: str, robot: str, folder: Path | None = None, trajectory: str | None = None) -> str:
    """The command that trains a model of `kind`: into `folder` where given, by its preset where the folder
    is one that `safediff train --preset` writes, else with --out; `--trajectory` only for the kinds of
    one trajectory kind."""
    if folder is None:
        where = ""
    elif folder.resolve().parent.parent == RUNS_FOLDER.resolve():
        where = f" --preset {folder.parent.name}"
    else:
        where = f" --out {folder}"
    states_actions = (
        " --trajectory states-actions" if trajectory == "states-actions" and kind in TRAJECTORY_MODELS else ""
    )
    return f"safediff train {kind} --robot {robot}{states_actions}{where}"


def _refuse_one_robot(folder: Path, advice: str) -> None:
    """Refuse one robot's checkpoint folder (its diffusion models lie in it directly) where a
    folder of robot folders is wanted: the old meaning of `evaluate --checkpoints`."""
    if any(folder.glob("diffusion-*.pt")):
        raise ValueError(
            f"{folder} is one robot's checkpoint folder; {advice} (--checkpoints is a folder with one folder per robot)"
        )


def _existing_folder(folder: Path, what: str, origin: str, advice: str = "") -> Path:
    if folder.is_dir():
        return folder
    where = f"{folder}" + ("" if folder.is_absolute() else f" (relative to the working directory {Path.cwd()})")
    kind = "is a file, not a folder" if folder.exists() else "does not exist"
    raise FileNotFoundError(
        f"{what} {where}{', ' + origin if origin else ''} {kind}{advice}; pass --preset P for the models "
        f"`safediff train --preset P` wrote ({RUNS_FOLDER}/P/<robot>), --checkpoints FOLDER, or set "
        f"${CHECKPOINTS_VARIABLE} to a folder with one checkpoint folder per robot (the shipped ones are in "
        f"{SHIPPED_CHECKPOINTS / SHIPPED_PRESET})"
    )


def is_shipped(path: str | Path) -> bool:
    """Whether `path` lies in the shipped checkpoints: the installed package's, or any folder
    marked read-only (the repository's own copy, whichever copy is installed)."""
    resolved = Path(path).resolve()
    return any(
        folder == SHIPPED_CHECKPOINTS or (folder / READ_ONLY_MARKER).is_file()
        for folder in (resolved, *resolved.parents)
    )


def refuse_shipped(path: str | Path) -> None:
    if is_shipped(path):
        raise ValueError(
            f"{path} is inside the shipped checkpoints, which no command writes; "
            f"train into another folder (the default is {RUNS_FOLDER}/<preset>/<robot>) "
            "and point evaluate --models at it"
        )


def _writable_from(path: Path, folder: Path, what: str) -> None:
    """Create and remove a file in `folder`, where `path` is written, or in its nearest existing
    ancestor. Permission bits cannot tell: they let root write anywhere, read-only mounts and
    /proc included. Nothing is left behind, and no missing folder is made."""
    ancestor = folder
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise ValueError(f"cannot write the {what} {path}: {ancestor} is a file, not a folder")
    try:
        with tempfile.NamedTemporaryFile(dir=ancestor, prefix=".safediff-probe-"):
            pass
    except OSError as error:
        raise ValueError(
            f"cannot write the {what} {path}: creating a file in {ancestor} failed ({error.strerror}); "
            "give a location this process can write in"
        ) from None


def check_output_file(path: str | Path, what: str, overwrite: bool = True, suffixes: Iterable[str] = ()) -> Path:
    """Refuse a file output that would fail or replace something: call before the work."""
    path = Path(path)
    suffixes = tuple(suffixes)
    if path.is_dir():
        raise ValueError(f"{what} {path} is a folder; give a file name")
    if suffixes and path.suffix.lower() not in suffixes:
        raise ValueError(f"{what} {path} must end in one of {list(suffixes)}")
    if path.exists() and not overwrite:
        raise ValueError(f"{what} {path} exists; pass --overwrite to replace it, or give another path")
    refuse_shipped(path)
    _writable_from(path, path.parent, what)
    return path


def check_output_folder(path: str | Path, what: str) -> Path:
    """Refuse a folder output that exists as a file or cannot be made: call before the work."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ValueError(f"{what} {path} is a file; give a folder")
    refuse_shipped(path)
    _writable_from(path, path, what)
    return path


def check_replaceable(paths: Iterable[Path], what: str, overwrite: bool, instead: str = "") -> None:
    """Refuse to start work that would replace existing files, unless asked to; `instead` says
    what else the user may want (continue the run those files hold, say)."""
    existing = [str(p) for p in paths if p.exists()]
    if existing and not overwrite:
        raise ValueError(
            f"{what} would replace {', '.join(existing)}; {instead + ', or ' if instead else ''}pass --overwrite to "
            "replace, or choose another output"
        )
