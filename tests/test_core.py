import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hdtsim.core.frames import Pose
from hdtsim.core.rundir import RunDir, atomic_path, write_json_atomic
from hdtsim.core.schemas import Column, SchemaError, TableSchema, read_table, write_table
from hdtsim.core.seeds import derive_seed, stream


def test_streams_are_reproducible_and_independent():
    a1 = stream(7, "a").normal(size=5)
    a2 = stream(7, "a").normal(size=5)
    b = stream(7, "b").normal(size=5)
    c = stream(8, "a").normal(size=5)
    assert np.array_equal(a1, a2)
    assert not np.allclose(a1, b) and not np.allclose(a1, c)
    assert derive_seed(1, "case") == derive_seed(1, "case") != derive_seed(1, "case2")
    with pytest.raises(ValueError):
        stream(-1, "a")


def test_pose_compose_inverse_apply():
    rng = np.random.default_rng(0)
    A = Pose(Rotation.random(random_state=1), rng.normal(size=3))
    B = Pose(Rotation.random(random_state=2), rng.normal(size=3))
    p = rng.normal(size=(10, 3))
    np.testing.assert_allclose((A @ B).apply(p), A.apply(B.apply(p)), atol=1e-12)
    np.testing.assert_allclose(A.inverse().apply(A.apply(p)), p, atol=1e-12)
    np.testing.assert_allclose(Pose.from_matrix(A.as_matrix()).apply(p), A.apply(p), atol=1e-12)


def test_atomic_write_leaves_nothing_on_error(tmp_path):
    target = tmp_path / "x.bin"
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_bytes(b"half")
            raise RuntimeError("boom")
    assert not target.exists()
    assert list(tmp_path.iterdir()) == []


SCHEMA = TableSchema("demo", (Column("t", "float64", "s"), Column("range_m", "float64", "m"),
                              Column("frame", "int32", "1"), Column("kind", "str")))


def test_table_round_trip_and_unit_check(tmp_path):
    data = {"t": np.arange(4.0), "range_m": np.linspace(1, 2, 4), "frame": np.arange(4), "kind": list("abcd")}
    p = write_table(tmp_path / "t.parquet", SCHEMA, data)
    back = read_table(p, SCHEMA)
    np.testing.assert_array_equal(back["range_m"], data["range_m"])
    assert list(back["kind"]) == list("abcd")
    bad = TableSchema("demo", (Column("t", "float64", "ms"), Column("range_m", "float64", "m"),
                               Column("frame", "int32", "1"), Column("kind", "str")))
    with pytest.raises(SchemaError, match="unit mismatch"):
        read_table(p, bad)
    with pytest.raises(SchemaError, match="missing columns"):
        write_table(tmp_path / "u.parquet", SCHEMA, {"t": [1.0]})
    # identical data, identical bytes
    p2 = write_table(tmp_path / "t2.parquet", SCHEMA, data)
    assert p.read_bytes() == p2.read_bytes()


def test_manifest_written_last_with_hashes(tmp_path):
    run = RunDir(tmp_path / "run").create()
    write_json_atomic(run.truth / "a.json", {"x": 1})
    assert not run.is_complete()
    run.write_manifest(config={"k": 1}, seed=3, stage="target", timings_s={"target": 0.1})
    m = run.read_manifest()
    assert run.is_complete() and m["seed"] == 3 and "truth/a.json" in m["files"]
    run.write_manifest(config={"k": 1}, seed=3, stage="simulate", timings_s={"simulate": 0.2})
    assert run.read_manifest()["stages"] == ["target", "simulate"]
