"""Policy tables as data files, and the library that picks one for a speed.

A policy file is a numpy ``.npz`` archive, read with ``allow_pickle=False``:

==================  ==========================================================
array               meaning
==================  ==========================================================
``metadata``        0-d unicode array: JSON object (see :data:`FORMAT_VERSION`)
``axis_<name>``     one 1-D state grid axis per state dimension
``action_<name>``   action table on the state grid, one per action
``value``           cost-to-go table on the state grid
==================  ==========================================================

The metadata holds ``format_version``, ``model``, ``v`` (m/s, the desired
velocity of the cost), model ``params``, cost ``weights``, ``discount``, the
``grid`` resolution, the closed-loop ``equilibrium`` and ``content_sha256``:
the SHA-256 of every array's name, dtype, shape and bytes in sorted order and
of the metadata without that key.  A directory of policies also has
``index.json`` listing every file with its whole-file SHA-256 and a readable
copy of its metadata.  Anything that
does not match is refused with :class:`PolicyFileError`, naming the file and
the reason.
"""
from __future__ import annotations

import hashlib
import json
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .dp.grid import Grid

FORMAT_VERSION = 1
INDEX_NAME = "index.json"


class PolicyFileError(Exception):
    """A policy file or directory that cannot be used; the message says which and why."""

    def __init__(self, path, reason: str):
        self.path = str(path)
        self.reason = reason
        super().__init__(f"{path}: {reason}")


@dataclass
class PolicyTable:
    """One control law: action tables and value over a Poincare state grid."""

    model: str
    v: float
    state_names: tuple
    state_axes: tuple
    action_names: tuple
    actions: dict                      # name -> array shaped like the grid
    value: np.ndarray
    metadata: dict = field(default_factory=dict)

    def __post_init__(self):
        self.state_axes = tuple(np.asarray(a, dtype=float) for a in self.state_axes)
        self.grid = Grid(self.state_axes)
        self.actions = {k: np.asarray(v, dtype=float).reshape(self.grid.shape)
                        for k, v in self.actions.items()}
        self.value = np.asarray(self.value, dtype=float).reshape(self.grid.shape)
        # lookup()'s constants: each action table flat, with its range
        self._flat = {k: (a.reshape(-1), a.min(), a.max()) for k, a in self.actions.items()}

    @property
    def equilibrium(self) -> dict:
        return self.metadata.get("equilibrium", {})

    def lookup(self, state) -> dict:
        """Actions at ``state`` (array-like, last axis = state dims) by multilinear interpolation.

        States outside the grid are clamped to it.
        """
        pts = np.asarray(state, dtype=float)
        if pts.ndim == 0:
            pts = pts[None]
        index, weight = self.grid.weights(pts)
        # a convex combination stays inside the table's range; clipping removes the
        # last-bit overshoot (1 + 2e-16 N m) that an actuator-limit check would refuse
        return {k: np.minimum(np.maximum(np.sum(a[index] * weight, axis=-1), lo), hi)
                for k, (a, lo, hi) in self._flat.items()}

    def action(self, *state) -> tuple:
        """Scalar convenience: actions (in ``action_names`` order) at one state."""
        out = self.lookup(np.asarray(state, dtype=float))
        return tuple(float(out[k]) for k in self.action_names)

    # -- files ---------------------------------------------------------------
    def _arrays(self) -> dict:
        arrays = {f"axis_{n}": a for n, a in zip(self.state_names, self.state_axes)}
        arrays.update({f"action_{n}": self.actions[n] for n in self.action_names})
        arrays["value"] = self.value
        return arrays

    def save(self, path) -> str:
        """Write the policy file; returns the whole-file SHA-256."""
        meta = dict(self.metadata)
        meta.update(format_version=FORMAT_VERSION, model=self.model, v=float(self.v),
                    state_names=list(self.state_names), action_names=list(self.action_names))
        meta.pop("content_sha256", None)
        arrays = self._arrays()
        meta["content_sha256"] = content_hash(arrays, meta)
        self.metadata = meta
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp")
        with open(tmp, "wb") as f:
            np.savez_compressed(f, metadata=np.array(json.dumps(meta, sort_keys=True)), **arrays)
        os.replace(tmp, path)
        return file_sha256(path)


def content_hash(arrays: dict, meta: dict) -> str:
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(name.encode())
        h.update(str(a.dtype).encode())
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    body = {k: v for k, v in meta.items() if k != "content_sha256"}
    h.update(json.dumps(body, sort_keys=True).encode())
    return h.hexdigest()


def file_sha256(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def load_policy(path, expected_sha256: str | None = None) -> PolicyTable:
    """Load and verify one policy file. Raises PolicyFileError with the reason."""
    path = Path(path)
    if not path.is_file():
        raise PolicyFileError(path, "no such file")
    if expected_sha256 is not None and file_sha256(path) != expected_sha256:
        raise PolicyFileError(path, "file SHA-256 does not match the index: the file was changed "
                                    "after it was written; re-run `walker_dp solve`")
    try:
        with np.load(path, allow_pickle=False) as z:
            names = set(z.files)
            if "metadata" not in names:
                raise PolicyFileError(path, "not a policy file: no 'metadata' array")
            meta = json.loads(str(z["metadata"]))
            arrays = {n: z[n] for n in names if n != "metadata"}
    except PolicyFileError:
        raise
    except ValueError as e:
        # numpy refuses object arrays (pickles) when allow_pickle=False
        raise PolicyFileError(path, f"refused: {e} (policy files never contain pickled objects)") from None
    except (zipfile.BadZipFile, OSError, EOFError, KeyError, json.JSONDecodeError) as e:
        raise PolicyFileError(path, f"truncated or corrupt file ({type(e).__name__}: {e}); "
                                    "restore it or re-run `walker_dp solve`") from None
    except Exception as e:  # zlib.error and friends from a damaged member
        raise PolicyFileError(path, f"corrupt file ({type(e).__name__}: {e})") from None
    if not isinstance(meta, dict):
        raise PolicyFileError(path, "metadata is not a JSON object")
    version = meta.get("format_version")
    if version != FORMAT_VERSION:
        raise PolicyFileError(path, f"format version {version!r} is not supported "
                                    f"(this build reads version {FORMAT_VERSION})")
    try:
        state_names = tuple(meta["state_names"])
        action_names = tuple(meta["action_names"])
        model, v, stored = meta["model"], float(meta["v"]), meta["content_sha256"]
    except (KeyError, TypeError, ValueError) as e:
        raise PolicyFileError(path, f"metadata lacks a required key ({e})") from None
    if content_hash(arrays, meta) != stored:
        raise PolicyFileError(path, "content SHA-256 mismatch: the tables or metadata were altered")
    try:
        axes = [arrays[f"axis_{n}"] for n in state_names]
        acts = {n: arrays[f"action_{n}"] for n in action_names}
        value = arrays["value"]
    except KeyError as e:
        raise PolicyFileError(path, f"missing array {e}") from None
    for name, a in list(acts.items()) + [("value", value)] + [(f"axis {i}", x) for i, x in enumerate(axes)]:
        if a.dtype.kind != "f" or not np.all(np.isfinite(a)):
            raise PolicyFileError(path, f"array {name!r} is not finite floating point")
    try:
        return PolicyTable(model, v, state_names, axes, action_names, acts, value, meta)
    except ValueError as e:
        raise PolicyFileError(path, f"inconsistent tables: {e}") from None


def policy_filename(v: float) -> str:
    return f"v{v:05.2f}.npz"


def write_index(directory, policies) -> Path:
    """Write ``index.json`` for a directory of saved policies (list of (PolicyTable, file sha))."""
    directory = Path(directory)
    entries = [{"file": policy_filename(pol.v), "v": pol.v, "sha256": sha, "metadata": pol.metadata}
               for pol, sha in sorted(policies, key=lambda ps: ps[0].v)]
    model = policies[0][0].model if policies else ""
    index = {"format_version": FORMAT_VERSION, "model": model, "policies": entries}
    path = directory / INDEX_NAME
    path.write_text(json.dumps(index, indent=2, sort_keys=True) + "\n")
    return path


class PolicyLibrary:
    """The policies of one model, ordered by equilibrium forward speed."""

    def __init__(self, policies):
        if not policies:
            raise ValueError("a policy library needs at least one policy")
        self.policies = sorted(policies, key=lambda p: p.equilibrium.get("forward_speed", p.v))
        self.model = self.policies[0].model

    @classmethod
    def load(cls, directory) -> "PolicyLibrary":
        """Load every policy listed in ``directory/index.json``, verifying each file."""
        directory = Path(directory)
        index_path = directory / INDEX_NAME
        if not index_path.is_file():
            raise PolicyFileError(index_path, "no policy index; run `walker_dp solve --out DIR` "
                                              "or point policy_dir at the shipped policies/")
        try:
            index = json.loads(index_path.read_text())
            entries = index["policies"]
            if index.get("format_version") != FORMAT_VERSION:
                raise PolicyFileError(index_path, f"index format version {index.get('format_version')!r} "
                                                  f"is not supported")
        except PolicyFileError:
            raise
        except (ValueError, KeyError, TypeError) as e:
            raise PolicyFileError(index_path, f"unreadable index ({e})") from None
        if not entries:
            raise PolicyFileError(index_path, "index lists no policies")
        pols = []
        for e in entries:
            name = str(e.get("file", ""))
            if not name or os.sep in name or name.startswith("."):
                raise PolicyFileError(index_path, f"bad file name in index: {name!r}")
            pols.append(load_policy(directory / name, expected_sha256=e.get("sha256")))
        return cls(pols)

    @property
    def speeds(self) -> np.ndarray:
        """Equilibrium forward speeds (m/s), ascending."""
        return np.array([p.equilibrium["forward_speed"] for p in self.policies])

    @property
    def speed_range(self) -> tuple:
        s = self.speeds
        return float(s[0]), float(s[-1])

    def select(self, speed: float) -> tuple:
        """(index, policy) whose equilibrium forward speed is closest to ``speed`` (m/s)."""
        if not np.isfinite(speed):
            raise ValueError(f"speed must be finite, got {speed!r}")
        i = int(np.argmin(np.abs(self.speeds - speed)))
        return i, self.policies[i]

    def blend(self, speed: float) -> "BlendedPolicy":
        """A control law for any forward speed (m/s) inside the library's range.

        The actions of the two policies whose equilibrium speeds bracket
        ``speed`` are mixed linearly in speed; outside the range the end
        policy is used.  (Beyond the paper: it tracks a continuum of speeds.)
        """
        if not np.isfinite(speed):
            raise ValueError(f"speed must be finite, got {speed!r}")
        s = self.speeds
        if speed <= s[0] or len(s) == 1:
            return BlendedPolicy(self.policies[0], self.policies[0], 0.0, float(speed))
        if speed >= s[-1]:
            return BlendedPolicy(self.policies[-1], self.policies[-1], 0.0, float(speed))
        i = int(np.searchsorted(s, speed) - 1)
        w = float((speed - s[i]) / (s[i + 1] - s[i]))
        return BlendedPolicy(self.policies[i], self.policies[i + 1], w, float(speed))

    def by_v(self, v: float) -> PolicyTable:
        """The policy designed with desired velocity ``v`` in the cost (m/s)."""
        for p in self.policies:
            if abs(p.v - v) < 1e-9:
                return p
        raise KeyError(f"no policy with v = {v} (have {[p.v for p in self.policies]})")


@dataclass
class BlendedPolicy:
    """Actions ``(1 - w) a_lo(x) + w a_hi(x)`` of two neighbouring policies."""

    lo: PolicyTable
    hi: PolicyTable
    weight: float
    speed: float  # commanded forward speed, m/s

    @property
    def action_names(self):
        return self.lo.action_names

    @property
    def state_names(self):
        return self.lo.state_names

    @property
    def state_axes(self):
        return self.lo.state_axes      # the library's policies share one grid

    @property
    def model(self) -> str:
        return self.lo.model

    @property
    def v(self) -> float:
        return (1 - self.weight) * self.lo.v + self.weight * self.hi.v

    def lookup(self, state) -> dict:
        a, b = self.lo.lookup(state), self.hi.lookup(state)
        return {k: np.clip((1 - self.weight) * a[k] + self.weight * b[k],
                           np.minimum(a[k], b[k]), np.maximum(a[k], b[k])) for k in a}

    action = PolicyTable.action
