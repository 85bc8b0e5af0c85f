"""testbed.forest: evaluation equal to scikit-learn's predict_proba, and bad model files refused."""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from sklearn.ensemble import RandomForestClassifier

from testbed.errors import InputError
from testbed.forest import CompiledForest, check_model_for, export_forest, load_model, save_model

GOALS = ["a", "b", "c"]
FEATURES = [f"{g}.{k}" for g in GOALS for k in ("distance", "bearing", "approach_speed")]


@pytest.fixture(scope="module")
def fitted():
    rng = np.random.default_rng(7)
    X = rng.normal(size=(4000, 9))
    y = ((X[:, 0] + 0.5 * X[:, 3] + rng.normal(size=4000) > 0).astype(int) + (X[:, 6] > 0.4)).astype(int)
    forest = RandomForestClassifier(n_estimators=50, random_state=3, n_jobs=1).fit(X, y)
    return forest, export_forest(forest, GOALS, FEATURES, {"world": {"name": "unit"}})


@pytest.fixture(scope="module")
def model_file(fitted, tmp_path_factory):
    return save_model(fitted[1], tmp_path_factory.mktemp("model") / "forest.npz")


def random_rows(forest, n: int, seed: int) -> np.ndarray:
    """Rows spread wider than the training data, a quarter of the cells set exactly to a
    threshold the forest uses (the x <= threshold boundary, in float32)."""
    rng = np.random.default_rng(seed)
    X = rng.normal(scale=2.0, size=(n, 9))
    thresholds = np.concatenate([e.tree_.threshold[e.tree_.children_left >= 0] for e in forest.estimators_])
    features = np.concatenate([e.tree_.feature[e.tree_.children_left >= 0] for e in forest.estimators_])
    pick = rng.integers(len(thresholds), size=n * 9 // 4)
    rows = rng.integers(n, size=len(pick))
    X[rows, features[pick]] = thresholds[pick].astype(np.float32)
    return X


def test_equal_to_predict_proba_on_10000_rows(fitted, model_file):
    forest, _ = fitted
    compiled = CompiledForest(load_model(model_file))
    X = random_rows(forest, 10_000, seed=11)
    expected = forest.predict_proba(X)
    batch = compiled.predict_proba(X)
    rows = np.array([compiled.predict_proba_row(x) for x in X])
    assert np.abs(batch - expected).max() <= 1e-12
    assert np.abs(rows - expected).max() <= 1e-12
    assert np.allclose(rows.sum(axis=1), 1.0)


@pytest.fixture(scope="module")
def binary():
    """Binary, deep and pruned by leaf size: the shape of the per-goal forests."""
    rng = np.random.default_rng(5)
    X = rng.normal(size=(6000, 9))
    y = (X[:, 0] - 0.7 * X[:, 4] * X[:, 2] + rng.normal(size=6000) > 0).astype(int)
    forest = RandomForestClassifier(n_estimators=50, min_samples_leaf=10, max_depth=14, random_state=1, n_jobs=1)
    forest.fit(X, y)
    return forest, CompiledForest(export_forest(forest, ["no", "yes"], FEATURES))


@pytest.mark.parametrize("which", ["binary", "multiclass"])
def test_small_batches_equal_predict_proba_exactly(which, binary, fitted):
    forest, compiled = binary if which == "binary" else (fitted[0], CompiledForest(fitted[1]))
    assert max(e.tree_.max_depth for e in forest.estimators_) >= 12  # long walks down the trees
    rng = np.random.default_rng(13)
    sizes = [1, 1, 2, 3, 5, 8, 10, 40] + rng.integers(1, 11, size=200).tolist()
    X = random_rows(forest, sum(sizes), seed=17)
    start = 0
    for k in sizes:
        batch = X[start:start + k]
        start += k
        got = compiled.predict_proba(batch)
        assert got.shape == (k, forest.n_classes_)
        assert np.array_equal(got, forest.predict_proba(batch)), k
    assert np.array_equal(compiled.predict_proba_row(X[0]), forest.predict_proba(X[:1])[0])


def test_small_batches_refuse_bad_shapes_and_values(binary):
    _, compiled = binary
    for shape in [(3, 8), (9,), (1, 3, 9), (2, 10)]:
        with pytest.raises(ValueError, match="expected rows of 9 features"):
            compiled.predict_proba(np.zeros(shape))
    for bad in (np.nan, np.inf, -np.inf):
        X = np.zeros((4, 9))
        X[2, 5] = bad
        with pytest.raises(ValueError, match="finite"):
            compiled.predict_proba(X)


def test_read_only_arrays_as_joblib_workers_get_them(binary):
    """A forest sent to a worker arrives with its arrays memory-mapped read-only; the walk is
    compiled for those too, with the same results."""
    import joblib

    forest, compiled = binary
    X = random_rows(forest, 50, seed=23)
    mapped = joblib.Parallel(n_jobs=2, max_nbytes=1)(  # memory-map every array, however small
        joblib.delayed(lambda c, x: (c._left.flags.writeable, c.predict_proba(x)))(compiled, X[i:i + 5])
        for i in range(0, 50, 5))
    assert not any(writeable for writeable, _ in mapped)
    assert np.array_equal(np.concatenate([p for _, p in mapped]), forest.predict_proba(X))


def test_walk_is_compiled_in_memory_where_numba_cannot_cache(binary, monkeypatch):
    """numba refuses cache=True when it finds no writable place (a read-only install as another
    user); the walk is then compiled without a cache."""
    import numba

    from testbed import forest as forest_module

    real = numba.njit

    def njit(*args, cache=False, **kwargs):
        if cache:
            raise RuntimeError("cannot cache function '_descend': no locator available for file 'forest.py'")
        return real(*args, **kwargs)

    forest, _ = binary
    X = random_rows(forest, 20, seed=29)
    monkeypatch.setattr(numba, "njit", njit)
    forest_module._compiled_descend.cache_clear()
    try:
        compiled = CompiledForest(export_forest(forest, ["no", "yes"], [f"x{i}" for i in range(9)]))
        assert np.array_equal(compiled.predict_proba(X), forest.predict_proba(X))
    finally:
        forest_module._compiled_descend.cache_clear()


def test_round_trip_keeps_arrays_and_metadata(fitted, model_file):
    _, model = fitted
    loaded = load_model(model_file)
    for name in ("tree_offsets", "children_left", "children_right", "feature", "threshold", "value"):
        assert np.array_equal(getattr(loaded, name), getattr(model, name)), name
    assert loaded.metadata == json.loads(json.dumps(model.metadata))
    assert loaded.n_trees == 50 and loaded.classes == GOALS


def test_rejects_rows_of_the_wrong_width_or_not_finite(model_file):
    compiled = CompiledForest(load_model(model_file))
    with pytest.raises(ValueError):
        compiled.predict_proba(np.zeros((3, 8)))
    with pytest.raises(ValueError):
        compiled.predict_proba_row(np.full(9, np.nan))


def raw_arrays(path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as archive:
        return {k: archive[k].copy() for k in archive.files}


def write(path, arrays: dict) -> None:
    with open(path, "wb") as out:
        np.savez(out, **arrays)


def metadata_bytes(meta: dict) -> np.ndarray:
    return np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)


def first_internal(arrays) -> int:
    return int(np.flatnonzero(arrays["children_left"] >= 0)[0])


def tamper_child_out_of_range(a):
    a["children_left"][first_internal(a)] = 10**6


def tamper_cycle(a):
    i = int(np.flatnonzero(a["children_left"] >= 0)[1])
    a["children_right"][i] = 0  # back to the root


def tamper_shared_child(a):
    i = first_internal(a)
    a["children_right"][i] = a["children_left"][i]


def tamper_nan_threshold(a):
    a["threshold"][first_internal(a)] = np.nan


def tamper_feature(a):
    a["feature"][first_internal(a)] = 9


def tamper_value_sum(a):
    a["value"][0] = [1.0, 0.5, 0.5]


def tamper_negative_value(a):
    a["value"][0] = [1.5, -0.5, 0.0]


def tamper_value_shape(a):
    a["value"] = a["value"][:, :2]


def tamper_offsets(a):
    a["tree_offsets"][-1] += 5


def tamper_dtype(a):
    a["children_left"] = a["children_left"].astype(np.float64)


def tamper_unsigned(a):
    a["tree_offsets"] = a["tree_offsets"].astype(np.uint64)


def tamper_version(a):
    meta = json.loads(a["metadata"].tobytes())
    meta["format_version"] = 99
    a["metadata"] = metadata_bytes(meta)


def tamper_metadata_json(a):
    a["metadata"] = np.frombuffer(b"{not json", dtype=np.uint8)


def tamper_deep_metadata(a):
    a["metadata"] = np.frombuffer(b"[" * 100_000 + b"]" * 100_000, dtype=np.uint8)


def tamper_huge_integer(a):
    """An integer longer than Python converts from text (4300 digits): a ValueError in json."""
    a["metadata"] = np.frombuffer(b'{"a": ' + b"9" * 5000 + b"}", dtype=np.uint8)


def tamper_version_true(a):
    meta = json.loads(a["metadata"].tobytes())
    meta["format_version"] = True  # == 1 to Python
    a["metadata"] = metadata_bytes(meta)


def tamper_huge_n_trees(a):
    meta = json.loads(a["metadata"].tobytes())
    meta["n_trees"] = 10**400
    a["metadata"] = metadata_bytes(meta)


def tamper_missing_array(a):
    del a["threshold"]


def tamper_n_trees(a):
    meta = json.loads(a["metadata"].tobytes())
    meta["n_trees"] = 49
    a["metadata"] = metadata_bytes(meta)


@pytest.mark.parametrize("tamper, expected", [
    (tamper_child_out_of_range, "children_left"),
    (tamper_cycle, "children_right"),
    (tamper_shared_child, "not a tree"),
    (tamper_nan_threshold, "threshold"),
    (tamper_feature, "feature"),
    (tamper_value_sum, "value: node 0: class fractions sum to 2.0, not 1"),
    (tamper_negative_value, "non-negative"),
    (tamper_value_shape, "value"),
    (tamper_offsets, "tree_offsets"),
    (tamper_dtype, "children_left: expected signed integer values, got float64"),
    (tamper_unsigned, "tree_offsets: expected signed integer values, got uint64"),
    (tamper_version, "format_version"),
    (tamper_metadata_json, "not valid JSON"),
    (tamper_deep_metadata, "metadata: not valid JSON (nested too deeply)"),
    (tamper_huge_integer, "metadata: not readable JSON (an integer of more than "),
    (tamper_missing_array, "missing arrays threshold"),
    (tamper_n_trees, "n_trees"),
    (tamper_version_true, "metadata.format_version: this testbed reads version 1, got true"),
    (tamper_huge_n_trees, "metadata.n_trees: expected 50 (the trees in the file), got 100000...(401 digits)"),
])
def test_tampered_files_are_refused_with_one_line(model_file, tmp_path, tamper, expected):
    arrays = raw_arrays(model_file)
    tamper(arrays)
    path = tmp_path / "tampered.npz"
    write(path, arrays)
    with pytest.raises(InputError) as info:
        load_model(path)
    message = str(info.value)
    assert message.startswith(str(path)) and expected in message and "\n" not in message


def test_an_array_header_claiming_terabytes_is_refused(model_file, tmp_path):
    """value.npy's header claims 1e11 x 3 floats (2.4 TB): a bad file, not a MemoryError."""
    path = tmp_path / "huge.npz"
    with zipfile.ZipFile(model_file) as original, zipfile.ZipFile(path, "w") as out:
        for name in original.namelist():
            data = original.read(name)
            if name == "value.npy":
                header = io.BytesIO()
                np.lib.format.write_array_header_1_0(header, {"descr": "<f8", "fortran_order": False,
                                                              "shape": (10**11, 3)})
                data = header.getvalue() + bytes(64)
            out.writestr(name, data)
    with pytest.raises(InputError, match=r"huge.npz: not a readable model file \("):
        load_model(path)


def test_truncated_file_is_refused(model_file, tmp_path):
    path = tmp_path / "truncated.npz"
    data = model_file.read_bytes()
    for cut in (len(data) // 2, len(data) - 30, 100):
        path.write_bytes(data[:cut])
        with pytest.raises(InputError, match="truncated.npz"):
            load_model(path)


def test_random_bytes_and_missing_file_are_refused(tmp_path):
    path = tmp_path / "noise.npz"
    path.write_bytes(np.random.default_rng(0).bytes(5000))
    with pytest.raises(InputError, match="noise.npz"):
        load_model(path)
    with pytest.raises(InputError, match="no such model file"):
        load_model(tmp_path / "absent.npz")
    from testbed.forest import require_model_file

    for special in (tmp_path, Path("/dev/zero")):  # it said "no such model file"
        with pytest.raises(InputError, match=r": not a model file \(a folder, device or pipe\)$"):
            require_model_file(special)
    with pytest.raises(InputError, match=r"x{300}\.npz: cannot read \(File name too long\)"):
        load_model(tmp_path / ("x" * 300 + ".npz"))  # Path.is_file raises for it
    text = tmp_path / "text.npz"
    text.write_text("not a model\n")
    with pytest.raises(InputError, match=r"text.npz: not a model archive \(.npz\)"):
        load_model(text)


def test_pickle_inside_npz_is_refused(model_file, tmp_path):
    arrays = raw_arrays(model_file)
    arrays["metadata"] = np.array([{"format": "testbed-forest"}], dtype=object)
    path = tmp_path / "pickled.npz"
    with open(path, "wb") as out:
        np.savez(out, **arrays)
    with pytest.raises(InputError, match="pickled objects"):
        load_model(path)
    # A bare pickle (not an archive) is refused too.
    path.write_bytes(b"\x80\x04\x95" + bytes(200))
    with pytest.raises(InputError, match="pickled"):
        load_model(path)


def test_model_for_other_goals_is_refused(model_file):
    model = load_model(model_file)
    check_model_for(model, str(model_file), GOALS, FEATURES)
    with pytest.raises(InputError, match="for goals a, b, c, not a, b, d"):
        check_model_for(model, str(model_file), ["a", "b", "d"], FEATURES)
    with pytest.raises(InputError, match="feature layout"):
        check_model_for(model, str(model_file), GOALS, FEATURES[::-1])


def test_export_requires_labels_0_to_n(fitted):
    forest = RandomForestClassifier(n_estimators=2, random_state=0).fit(np.eye(4), [1, 2, 1, 2])
    with pytest.raises(ValueError, match="classes"):
        export_forest(forest, ["a", "b"], ["f0", "f1", "f2", "f3"])


def test_trees_that_are_a_single_leaf(tmp_path):
    # Tiny data: many bootstrap samples hold one class only, so those trees are a lone leaf.
    X = np.array([[0.0, 1.0], [1.0, 0.0], [2.0, 2.0], [3.0, 1.0]])
    forest = RandomForestClassifier(n_estimators=50, random_state=0).fit(X, [0, 0, 0, 1])
    assert any(e.tree_.node_count == 1 for e in forest.estimators_)
    compiled = CompiledForest(load_model(save_model(export_forest(forest, ["a", "b"], ["x", "y"]), tmp_path / "m.npz")))
    rows = np.random.default_rng(0).normal(scale=3.0, size=(500, 2))
    expected = forest.predict_proba(rows)
    assert np.abs(compiled.predict_proba(rows) - expected).max() <= 1e-12
    assert max(np.abs(compiled.predict_proba_row(r) - e).max() for r, e in zip(rows, expected)) <= 1e-12


def test_a_damaged_compiled_code_cache_is_compiled_again(tmp_path):
    """numba's cache files cut short or overwritten: the first call raised UnpicklingError or
    EOFError in every later run (MLOII and mloii-bayes failed in prepare) until the user found
    and deleted them; they are a cache miss, and are written again."""
    (tmp_path / "toy.py").write_text("from testbed.jit import compiled\n\n\n@compiled\ndef add(x):\n    return x + 1\n")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"),
               PYTHONPATH=os.pathsep.join([str(tmp_path), str(Path(__file__).parent.parent)]))

    def call() -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-c", "import toy; print(toy.add(41))"], capture_output=True, text=True,
                              env=env, timeout=120)

    assert call().stdout == "42\n"
    files = sorted(p for p in (tmp_path / "cache").rglob("*") if p.suffix in (".nbi", ".nbc"))
    assert {p.suffix for p in files} == {".nbi", ".nbc"}
    for damage in (lambda data: data[:len(data) // 2], lambda data: b""):
        for path in files:
            if path.suffix == ".nbc":
                path.write_bytes(damage(path.read_bytes()))
        again = call()
        assert again.returncode == 0 and again.stdout == "42\n", again.stderr
    files[0].write_bytes(b"garbage")  # the index too
    assert call().stdout == "42\n" and call().stdout == "42\n"
    for path in files:  # a pipe in place of the index, a folder in place of the data: opening a pipe blocked
        path.unlink()
    os.mkfifo(files[0])
    files[1].mkdir()
    assert call().stdout == "42\n"


def test_a_cache_that_cannot_be_rewritten_is_turned_off_not_raised():
    """Where the damaged index cannot be emptied, or a save cannot replace a file (a shared
    folder of another user's files), the function runs compiled in memory: numba's save read
    the damaged index again, or raised PermissionError, and MLOII failed in prepare."""
    from testbed.jit import _tolerate_damaged_cache

    class Cache:
        disabled = False

        def load_overload(self, sig, context):
            raise EOFError("Ran out of input")

        def save_overload(self, sig, data):
            raise PermissionError(1, "Operation not permitted")

        def flush(self):
            raise PermissionError(13, "Permission denied")

        def disable(self):
            self.disabled = True

    cache = Cache()
    _tolerate_damaged_cache(cache)
    assert cache.load_overload("sig", None) is None and cache.disabled
    cache.disabled = False
    assert cache.save_overload("sig", "data") is None and cache.disabled
