"""A random forest as plain node arrays: export from scikit-learn, a safe model file, fast evaluation.

The model file is an `.npz` archive read with `allow_pickle=False`, so loading it cannot run
code. It holds the trees' node arrays, concatenated in tree order (`tree_offsets[k]` is the
first node of tree k; child indices are local to their tree, -1 at leaves), and a JSON
`metadata` document stored as UTF-8 bytes:

    tree_offsets    int64  (n_trees + 1,)
    children_left   int32  (n_nodes,)    child index within the tree, -1 at a leaf
    children_right  int32  (n_nodes,)
    feature         int32  (n_nodes,)    feature tested at the node, -2 at a leaf
    threshold       float64 (n_nodes,)   go left when x[feature] <= threshold (x as float32)
    value           float64 (n_nodes, n_classes)  class fractions per node (rows sum to 1)
    metadata        uint8  (n_bytes,)    JSON: format, format_version, classes, features, ...

`load_model` checks everything before use: keys, dtypes, shapes, that every tree is a tree
(children come after their parent, as scikit-learn numbers them, and every node but the root
has exactly one parent), feature indices, finite thresholds and probability rows. Any problem
is an `InputError` naming the file and what is wrong.

`CompiledForest` evaluates the forest exactly as scikit-learn's `predict_proba` does (inputs
rounded to float32, `x <= threshold` goes left, per-tree leaf fractions summed in tree order and
divided by the number of trees): each (row, tree) pair walks down its tree in a loop compiled by
numba when the first `CompiledForest` is built (and cached on disk), a few microseconds for the
rows of one update.
"""

from __future__ import annotations

import functools
import json
import os
import sys
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from testbed.files import atomic_path, is_file
from testbed.errors import InputError
from testbed.values import finite_number, show_value

if TYPE_CHECKING:
    from sklearn.ensemble import RandomForestClassifier

FORMAT = "testbed-forest"
FORMAT_VERSION = 1
ARRAY_KEYS = ("tree_offsets", "children_left", "children_right", "feature", "threshold", "value", "metadata")
LEAF = -1
LEAF_FEATURE = -2


@dataclass(frozen=True)
class ForestModel:
    """A validated forest: node arrays (see the module docstring) and its metadata."""

    tree_offsets: np.ndarray
    children_left: np.ndarray
    children_right: np.ndarray
    feature: np.ndarray
    threshold: np.ndarray
    value: np.ndarray
    metadata: dict[str, Any]

    @property
    def n_trees(self) -> int:
        """The number of trees."""
        return len(self.tree_offsets) - 1

    @property
    def n_classes(self) -> int:
        """The number of classes (columns of `value`)."""
        return self.value.shape[1]

    @property
    def n_features(self) -> int:
        """The number of features a row has."""
        return int(self.metadata["n_features"])

    @property
    def classes(self) -> list[str]:
        """The class names, in label order."""
        return list(self.metadata["classes"])


def export_forest(forest: RandomForestClassifier, classes: list[str], features: list[str],
                  metadata: dict[str, Any] | None = None) -> ForestModel:
    """The node arrays of a fitted `RandomForestClassifier` whose labels are 0 .. n_classes - 1.

    `classes` names the labels in order, `features` the columns; `metadata` is added as is.
    """
    if not np.array_equal(forest.classes_, np.arange(len(classes))):
        raise ValueError(f"the forest's classes {forest.classes_.tolist()} are not 0 .. {len(classes) - 1}")
    if forest.n_features_in_ != len(features):
        raise ValueError(f"the forest has {forest.n_features_in_} features, {len(features)} are named")
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ARRAY_KEYS[1:-1]}
    offsets = [0]
    for tree in forest.estimators_:
        t = tree.tree_
        if t.n_outputs != 1:
            raise ValueError("only single-output forests can be exported")
        value = t.value[:, 0, :].astype(np.float64)
        total = value.sum(axis=1, keepdims=True)
        total[total == 0.0] = 1.0
        parts["children_left"].append(t.children_left.astype(np.int32))
        parts["children_right"].append(t.children_right.astype(np.int32))
        parts["feature"].append(np.where(t.children_left == LEAF, LEAF_FEATURE, t.feature).astype(np.int32))
        parts["threshold"].append(np.where(t.children_left == LEAF, LEAF_FEATURE, t.threshold).astype(np.float64))
        parts["value"].append(value / total)
        offsets.append(offsets[-1] + t.node_count)
    meta = {
        **(metadata or {}),
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "classes": list(classes),
        "features": list(features),
        "n_features": len(features),
        "n_trees": len(forest.estimators_),
    }
    arrays = {k: np.concatenate(v) for k, v in parts.items()}
    model = ForestModel(tree_offsets=np.array(offsets, dtype=np.int64), metadata=meta, **arrays)
    validate_model(model, "<exported forest>")
    return model


def save_model(model: ForestModel, path: str | Path) -> Path:
    """Write `model` to `path` atomically (a temporary file in the same folder, then rename)."""
    path = Path(path)
    meta = np.frombuffer(json.dumps(model.metadata, sort_keys=True).encode("utf-8"), dtype=np.uint8)
    with atomic_path(path) as tmp, tmp.open("wb") as out:
        np.savez_compressed(
            out, tree_offsets=model.tree_offsets, children_left=model.children_left,
            children_right=model.children_right, feature=model.feature, threshold=model.threshold,
            value=model.value, metadata=meta,
        )
        out.flush()
        os.fsync(out.fileno())
    return path


def require_model_file(path: str | Path) -> None:
    """InputError unless `path` is a file (what `load_model` checks first, for a command that
    wants to know before slower work)."""
    if not is_file(Path(path)):
        what = "no such model file" if not Path(path).exists() else "not a model file (a folder, device or pipe)"
        raise InputError(f"{path}: {what}")


def load_model(path: str | Path) -> ForestModel:
    """Read and validate a model file; any problem raises a one-line `InputError`."""
    path = Path(path)
    where = str(path)
    require_model_file(path)
    try:
        with path.open("rb") as fh:
            magic = fh.read(4)
    except OSError as exc:
        raise InputError(f"{where}: cannot read ({exc.strerror})") from None
    if magic[:1] == b"\x80":
        raise InputError(f"{where}: refused: the file holds pickled objects")
    if magic != b"PK\x03\x04":
        raise InputError(f"{where}: not a model archive (.npz)")
    try:
        # our own handle: np.load leaks the one it opens when the zip turns out unreadable
        with open(path, "rb") as fh, np.load(fh, allow_pickle=False) as archive:
            if not isinstance(archive, np.lib.npyio.NpzFile):
                raise InputError(f"{where}: not a model archive (.npz)")
            keys = set(archive.files)
            if keys != set(ARRAY_KEYS):
                missing = sorted(set(ARRAY_KEYS) - keys)
                extra = sorted(keys - set(ARRAY_KEYS))
                problem = f"missing arrays {', '.join(missing)}" if missing else f"unexpected arrays {', '.join(extra)}"
                raise InputError(f"{where}: {problem}")
            arrays = {k: archive[k] for k in ARRAY_KEYS}
    except InputError:
        raise
    except ValueError as exc:
        if "pickle" in str(exc):
            raise InputError(f"{where}: refused: the file holds pickled objects") from None
        raise InputError(f"{where}: not a readable model file ({_one_line(exc)})") from None
    except (OSError, EOFError, KeyError, zipfile.BadZipFile, zlib.error, MemoryError) as exc:
        # MemoryError: an array header claiming more than there is memory for
        raise InputError(f"{where}: not a readable model file ({_one_line(exc)})") from None
    meta_bytes = arrays.pop("metadata")
    if meta_bytes.dtype != np.uint8 or meta_bytes.ndim != 1:
        raise InputError(f"{where}: metadata: expected UTF-8 bytes (uint8), got {meta_bytes.dtype} {meta_bytes.shape}")
    try:
        metadata = json.loads(meta_bytes.tobytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"{where}: metadata: not valid JSON ({_one_line(exc)})") from None
    except RecursionError:
        raise InputError(f"{where}: metadata: not valid JSON (nested too deeply)") from None
    except ValueError:  # Python reads integers of at most sys.get_int_max_str_digits() digits
        raise InputError(f"{where}: metadata: not readable JSON (an integer of more than "
                         f"{sys.get_int_max_str_digits()} digits)") from None
    model = ForestModel(metadata=metadata, **arrays)
    validate_model(model, where)
    return model


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or exc.__class__.__name__


def _is_count(value: Any, expected: int) -> bool:
    """`value` is the integer `expected`, not a bool (JSON's true is 1 to Python) or a float."""
    return isinstance(value, int) and not isinstance(value, bool) and value == expected


def metadata_number(where: str, field: str, value: Any, *, minimum: float | None = None) -> float:
    """A numeric metadata field as a float: a finite number (not a bool, nor an integer too
    large for a float), at least `minimum`; else an InputError naming `where` and `field`."""
    if not finite_number(value) or (minimum is not None and value < minimum):
        bound = "" if minimum is None else f" >= {minimum:g}"
        raise InputError(f"{where}: {field}: expected a finite number{bound}, got {show_value(value)}")
    return float(value)


def validate_model(model: ForestModel, where: str) -> None:
    """Check a forest's arrays and metadata; raise InputError naming `where` and the problem."""

    def fail(field: str, problem: str) -> InputError:
        return InputError(f"{where}: {field}: {problem}")

    meta = model.metadata
    if not isinstance(meta, dict):
        raise fail("metadata", "expected a JSON object")
    if meta.get("format") != FORMAT:
        raise fail("metadata.format", f"expected {FORMAT!r}, got {show_value(meta.get('format'))}")
    if not _is_count(meta.get("format_version"), FORMAT_VERSION):
        raise fail("metadata.format_version", f"this testbed reads version {FORMAT_VERSION}, "
                   f"got {show_value(meta.get('format_version'))}")
    classes, features = meta.get("classes"), meta.get("features")
    for field, names in (("classes", classes), ("features", features)):
        if not isinstance(names, list) or not names or not all(isinstance(n, str) and n for n in names):
            raise fail(f"metadata.{field}", "expected a non-empty list of names")
        if len(set(names)) != len(names):
            raise fail(f"metadata.{field}", "names repeat")
    assert isinstance(classes, list) and isinstance(features, list)  # checked just above
    if not _is_count(meta.get("n_features"), len(features)):
        raise fail("metadata.n_features", f"expected {len(features)} (the named features), "
                   f"got {show_value(meta.get('n_features'))}")

    int_arrays = ("tree_offsets", "children_left", "children_right", "feature")
    for name in int_arrays + ("threshold", "value"):
        a = getattr(model, name)
        kind = "i" if name in int_arrays else "f"
        if not isinstance(a, np.ndarray) or a.dtype.kind != kind:
            raise fail(name, f"expected {'signed integer' if kind == 'i' else 'floating-point'} values, got {getattr(a, 'dtype', type(a))}")
    offsets = model.tree_offsets
    if offsets.ndim != 1 or len(offsets) < 2:
        raise fail("tree_offsets", f"expected at least two entries, got shape {offsets.shape}")
    n_nodes = int(offsets[-1])
    if offsets[0] != 0 or np.any(np.diff(offsets) <= 0):
        raise fail("tree_offsets", "must start at 0 and increase strictly")
    if not _is_count(meta.get("n_trees"), len(offsets) - 1):
        raise fail("metadata.n_trees", f"expected {len(offsets) - 1} (the trees in the file), "
                   f"got {show_value(meta.get('n_trees'))}")
    for name in ("children_left", "children_right", "feature", "threshold"):
        if getattr(model, name).shape != (n_nodes,):
            raise fail(name, f"expected shape ({n_nodes},) from tree_offsets, got {getattr(model, name).shape}")
    if model.value.shape != (n_nodes, len(classes)):
        raise fail("value", f"expected shape ({n_nodes}, {len(classes)}) (nodes x classes), got {model.value.shape}")

    left = model.children_left.astype(np.int64)
    right = model.children_right.astype(np.int64)
    starts = np.repeat(offsets[:-1], np.diff(offsets))
    local = np.arange(n_nodes) - starts
    size = np.repeat(np.diff(offsets), np.diff(offsets))
    leaf = left == LEAF
    if np.any(leaf != (right == LEAF)):
        raise fail("children_right", f"node {int(np.flatnonzero(leaf != (right == LEAF))[0])} has exactly one child")
    internal = ~leaf
    for name, child in (("children_left", left), ("children_right", right)):
        bad = internal & ((child <= local) | (child >= size))
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise fail(name, f"node {i}: child {int(child[i])} is out of range (after the node, within its tree)")
    children = np.concatenate([(left + starts)[internal], (right + starts)[internal]])
    parents = np.bincount(children, minlength=n_nodes)
    roots = offsets[:-1]
    expected = np.ones(n_nodes, dtype=np.int64)
    expected[roots] = 0
    if np.any(parents != expected):
        i = int(np.flatnonzero(parents != expected)[0])
        raise fail("children_left", f"node {i} has {int(parents[i])} parents (expected {int(expected[i])}): not a tree")
    feature = model.feature
    bad = internal & ((feature < 0) | (feature >= len(features)))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise fail("feature", f"node {i}: feature {int(feature[i])} is not in 0 .. {len(features) - 1}")
    if np.any(feature[leaf] != LEAF_FEATURE):
        raise fail("feature", f"leaves must have feature {LEAF_FEATURE}")
    if not np.all(np.isfinite(model.threshold)):
        raise fail("threshold", f"node {int(np.flatnonzero(~np.isfinite(model.threshold))[0])}: not finite")
    value = model.value
    if not np.all(np.isfinite(value)) or np.any(value < 0):
        raise fail("value", "class fractions must be finite and non-negative")
    sums = value.sum(axis=1)
    if np.any(np.abs(sums - 1.0) > 1e-9):
        i = int(np.flatnonzero(np.abs(sums - 1.0) > 1e-9)[0])
        raise fail("value", f"node {i}: class fractions sum to {float(sums[i])}, not 1")


def check_model_for(model: ForestModel, where: str, classes: list[str], features: list[str]) -> None:
    """The model must be for these goals (in this order) and this feature layout."""
    if model.classes != list(classes):
        raise InputError(f"{where}: metadata.classes: the model is for goals {', '.join(model.classes)}, "
                         f"not {', '.join(classes)}")
    if list(model.metadata["features"]) != list(features):
        raise InputError(f"{where}: metadata.features: the model's feature layout "
                         f"{', '.join(model.metadata['features'])} is not {', '.join(features)}")


def _float32_below(threshold: np.ndarray) -> np.ndarray:
    """The largest float32 <= each threshold: for float32 x, x <= t exactly when x <= this."""
    t32 = threshold.astype(np.float32)
    above = t32.astype(np.float64) > threshold
    t32[above] = np.nextafter(t32[above], np.float32(-np.inf))
    return t32


def _descend(X, roots, left, right, feature, threshold, value, out):
    """Sum into out (n_rows, n_classes) the leaf fractions every tree gives every row, then
    divide by the number of trees. left[node] < 0 at a leaf; go right when x > threshold."""
    n_trees = roots.shape[0]
    for i in range(X.shape[0]):
        for t in range(n_trees):
            node = roots[t]
            while left[node] >= 0:
                node = right[node] if X[i, feature[node]] > threshold[node] else left[node]
            for c in range(out.shape[1]):
                out[i, c] += value[node, c]
    out /= n_trees


@functools.cache
def _compiled_descend():
    """`_descend` compiled by numba (imported here: only forest evaluation needs it)."""
    from testbed.jit import compiled

    return compiled(_descend)


class CompiledForest:
    """Evaluates a `ForestModel` like scikit-learn's `predict_proba`, from its node arrays."""

    def __init__(self, model: ForestModel):
        offsets = model.tree_offsets.astype(np.int32)
        starts = np.repeat(offsets[:-1], np.diff(offsets))
        leaf = model.children_left == LEAF
        self.n_trees = model.n_trees
        self.n_features = model.n_features
        self.n_classes = model.n_classes
        self._roots = offsets[:-1].copy()
        self._left = np.where(leaf, -1, model.children_left + starts).astype(np.int32)
        self._right = np.where(leaf, -1, model.children_right + starts).astype(np.int32)
        self._feature = np.where(leaf, 0, model.feature).astype(np.int32)
        self._threshold = _float32_below(np.where(leaf, 0.0, model.threshold))
        self._value = np.ascontiguousarray(model.value, dtype=np.float64)
        self.predict_proba(np.zeros((1, self.n_features)))  # compile or load the walk now, not in a first update

    def predict_proba_row(self, x: np.ndarray) -> np.ndarray:
        """Class probabilities (n_classes,) for one feature row (n_features,)."""
        return self.predict_proba(np.asarray(x).reshape(1, self.n_features))[0]

    def predict_proba(self, X: np.ndarray) -> np.ndarray:
        """Class probabilities (n_rows, n_classes) for feature rows (n_rows, n_features)."""
        X = np.ascontiguousarray(X, dtype=np.float32)
        if X.ndim != 2 or X.shape[1] != self.n_features:
            raise ValueError(f"expected rows of {self.n_features} features, got shape {X.shape}")
        if not np.isfinite(X).all():
            raise ValueError("feature values must be finite")
        out = np.zeros((len(X), self.n_classes))
        _compiled_descend()(X, self._roots, self._left, self._right, self._feature, self._threshold, self._value, out)
        return out
