"""MuJoCo models compiled once a process, handed out as copies.

Every run compiles two models from its MJCF: the plant's (mjspace.sim.plant) and the
controller's geometry (:mod:`.clearance`). On the paper robot each compile takes about 28 ms:
the two are a tenth of the 0.6 s a 2 s pseudoinverse circle takes, and a study or the paper's
reproduction compiles the same few models again in every run of a worker process.
:func:`compiled` keeps each model it compiled and returns a copy (about 2 ms): an MjModel is
plain arrays, so the copy is the model MuJoCo would compile again, bit for bit, and the caller
may change it (timestep, gains) without touching the kept one.

The key (:func:`key`) is what the build reads: the file's path and bytes and those of every file
it names (its includes, read as well, and its meshes and textures: a file edited between two runs
is compiled again), and the caller's own description of its edits (`edits`, anything picklable:
pickle writes floats and numpy arrays exactly).
"""

from __future__ import annotations

import copy
import hashlib
import pickle
import re
import threading
from collections import OrderedDict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import mujoco

__all__ = ["key", "compiled", "clear", "KEPT"]

# models kept, least recently used dropped first: a run needs two, the paper's 103 runs six; each is
# about 4.8 MB on the paper robot (most of it the scene's texture), so at most about 40 MB
KEPT = 8
_models: OrderedDict[bytes, mujoco.MjModel] = OrderedDict()
_lock = threading.Lock()


def key(source: str | Path, edits: Any) -> bytes:
    """The model's key. `source`: the MJCF file the build reads (its path and bytes are in the
    key) or the MJCF text itself; `edits`: what the build changes beyond the file (picklable;
    equal edits must mean the same model)."""
    if isinstance(source, Path):
        what = _files(source.resolve())
    else:
        what = [("text", hashlib.sha256(source.encode()).digest())]
    return hashlib.sha256(pickle.dumps((what, edits), protocol=5)).digest()


# include, mesh, texture (a cube's six faces too: fileright, ...), hfield, skin
_FILE = re.compile(rb"""\bfile(?:right|left|up|down|front|back)?\s*=\s*["']([^"']+)["']""")
_DIRS = re.compile(rb"""\b(?:meshdir|texturedir|assetdir)\s*=\s*["']([^"']+)["']""")


def _files(main: Path) -> list[tuple[str, bytes]]:
    """(path, sha256) of the MJCF file and of every file it names, includes followed. MuJoCo looks
    for a name beside the main file or in the compiler's asset folders; every place where a file
    of that name exists is in the list, so none of them can change unseen."""
    out: dict[str, bytes] = {}
    todo, places = [main], [main.parent]
    while todo:
        path = todo.pop()
        text = path.read_bytes()
        out[str(path)] = hashlib.sha256(text).digest()
        places += [main.parent / d.decode() for d in _DIRS.findall(text)]
        for name in _FILE.findall(text):
            for where in {path.parent, *places}:
                f = (where / name.decode()).resolve()
                if str(f) not in out and f.is_file():
                    if f.suffix.lower() == ".xml":
                        todo.append(f)
                    else:
                        out[str(f)] = hashlib.sha256(f.read_bytes()).digest()
    return sorted(out.items())


def compiled(model_key: bytes, build: Callable[[], mujoco.MjModel]) -> mujoco.MjModel:
    """A copy of the model `build()` compiles, `model_key` its key(); build's errors pass
    through, and nothing is kept."""
    with _lock:  # runs built on several threads at once share it too
        m = _models.get(model_key)
        if m is None:
            m = _models[model_key] = build()
            while len(_models) > KEPT:
                _models.popitem(last=False)
        else:
            _models.move_to_end(model_key)
        return copy.copy(m)


def clear() -> None:
    """Forget every kept model (the next compiled() of each compiles again)."""
    with _lock:
        _models.clear()
