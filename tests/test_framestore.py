"""The persistent render cache (grader.engine.framestore, grader.grading.references, grader.grading.warming):
content-addressed by everything that decides an image, safe with concurrent writers, bounded, never a wrong image;
a grade from a warm cache is the grade from a cold one."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from grader.engine import framestore
from grader.engine.framestore import FrameStore, cache_dir_setting, max_bytes_setting, user_cache_dir
from grader.engine.render import Frame, Renderer
from grader.grading import references
from grader.grading.mistakes import MISTAKES, get_mistake, variant_key
from grader.grading.references import CLAMP_AFTER_INTERPOLATION, WorkerCache, open_store, render_environment
from grader.spec.scene import LightingModel, all_models, resolve_scene

STUDENTS = Path(__file__).resolve().parent / "students"
REPO = Path(__file__).resolve().parents[1]


def _frame(h: int = 6, w: int = 9, seed: int = 0) -> Frame:
    rng = np.random.default_rng(seed)
    coverage = rng.random((h, w)) < 0.5
    colour = rng.random((h, w, 4), dtype=np.float32)
    colour[~coverage] = 0.0
    colour[0, 0] = np.nan  # values are kept bit for bit, NaN included
    coverage[0, 0] = True
    return Frame(colour, coverage)


def _same(a: Frame, b: Frame) -> bool:
    return a.colour.dtype == b.colour.dtype and a.colour.tobytes() == b.colour.tobytes() and \
        np.array_equal(a.coverage, b.coverage)


def test_a_frame_read_back_is_bit_identical_in_both_encodings(tmp_path):
    store = FrameStore(tmp_path, environment=("env",))
    sparse = _frame()
    dense = _frame(seed=1)
    dense.colour[~dense.coverage] = np.arange(np.count_nonzero(~dense.coverage) * 4, dtype=np.float32).reshape(-1, 4)
    signed_zero = _frame(seed=2)  # -0.0 and 0.0 compare equal but are different bits: not one background value
    signed_zero.colour[np.flatnonzero(~signed_zero.coverage.ravel())[0] // 9, :, :] *= -1.0
    covered = Frame(np.random.default_rng(3).random((4, 5, 4), dtype=np.float32), np.ones((4, 5), bool))
    frames = [sparse, dense, signed_zero, covered]
    for i, frame in enumerate(frames):
        store.put(("k", i), frame)
        back = store.get(("k", i))
        assert back is not None and _same(back, frame) and back.colour.flags.writeable
    assert store.get(("k", len(frames))) is None
    assert (store.stats.hits, store.stats.misses, store.stats.writes) == (4, 1, 4)
    assert sorted(p.suffix for p in tmp_path.iterdir()) == [".frame"] * 4  # no temporary file left


def test_a_deferred_store_writes_at_flush_in_the_callers_thread(tmp_path, monkeypatch):
    """deferred: put() keeps the entry and writes nothing; flush() writes every kept entry, in order, in the
    caller's thread; a bad frame or array is refused at put(); past DEFERRED_MAX_BYTES the entries are written
    at once."""
    import threading

    store = FrameStore(tmp_path, environment=("env",), deferred=True)
    writers: list[str] = []
    write = FrameStore._write

    def recorded(self, *args):
        writers.append(threading.current_thread().name)
        return write(self, *args)

    monkeypatch.setattr(FrameStore, "_write", recorded)
    frames = [_frame(seed=k) for k in range(5)]
    for k, frame in enumerate(frames):
        store.put(("k", k), frame)
    store.put_arrays(("a",), {"x": np.arange(7, dtype=np.int16)})
    assert (writers, store.pending, list(tmp_path.glob("*.frame"))) == ([], 6, [])
    with pytest.raises(ValueError, match="colour must be"):
        store.put(("bad",), Frame(np.zeros((4, 4, 3), np.float32), np.ones((4, 4), bool)))
    with pytest.raises(ValueError, match="object"):
        store.put_arrays(("bad",), {"x": np.array(["text"], dtype=object)})
    store.flush()
    assert writers == [threading.current_thread().name] * 6 and store.pending == 0
    assert (store.stats.writes, len(list(tmp_path.glob("*.frame")))) == (6, 6)
    fresh = FrameStore(tmp_path, environment=("env",))
    assert all(_same(fresh.get(("k", k)), frame) for k, frame in enumerate(frames))
    assert np.array_equal(fresh.get_arrays(("a",))["x"], np.arange(7, dtype=np.int16))
    store.flush()
    assert store.stats.writes == 6  # nothing written twice

    monkeypatch.setattr(framestore, "DEFERRED_MAX_BYTES", frames[0].colour.nbytes * 2 + 1)
    bounded = FrameStore(tmp_path / "bounded", environment=("env",), deferred=True)
    for k, frame in enumerate(frames[:3]):
        bounded.put(("k", k), frame)
    assert (bounded.pending, bounded.stats.writes) == (0, 3)  # the third passed the bound: all written


_FORKED = """
import os, sys, numpy as np
from grader.engine.framestore import FrameStore
from grader.engine.render import Frame
store = FrameStore(sys.argv[1], environment=("env",), deferred=True)
store.put(("parent",), Frame(np.zeros((4, 4, 4), np.float32), np.ones((4, 4), bool)))
pid = os.fork()
if pid == 0:
    store.flush()  # the parent's entry is not the child's to write
    store.put(("child",), Frame(np.ones((4, 4, 4), np.float32), np.ones((4, 4), bool)))
    store.flush()
    os._exit(0 if store.stats.writes == 1 else 1)
_, status = os.waitpid(pid, 0)
assert os.waitstatus_to_exitcode(status) == 0
assert store.pending == 1
# at exit, the parent writes its own entry
"""


def test_a_forked_child_writes_only_its_own_deferred_entries_and_the_parent_its_own_at_exit(tmp_path):
    run = subprocess.run([sys.executable, "-c", _FORKED, str(tmp_path)], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    fresh = FrameStore(tmp_path, environment=("env",))
    parent, child = fresh.get(("parent",)), fresh.get(("child",))
    assert parent is not None and float(parent.colour.max()) == 0.0
    assert child is not None and float(child.colour.min()) == 1.0
    assert fresh.count() == 2


def test_changing_any_part_of_a_render_key_is_a_miss(tmp_path, monkeypatch, renderer):
    """Scene data, lighting model, extra defines, mistake, size, renderer settings, reference version, GL
    renderer and driver version strings, grader version: each changes the entry's name."""
    scene = resolve_scene("diffuse-spheres")
    model = LightingModel.parse("gouraud/blinn-phong")
    cache = WorkerCache(renderer, FrameStore(tmp_path, environment=render_environment(renderer.ctx)))
    frame = _frame()
    base = cache.reference_key(scene, model)
    base_variant = variant_key(scene, model, get_mistake("light-direction-reversed"), (360, 160), renderer.settings)
    cache.frames[base] = frame
    assert cache.store is not None
    cache.store.put(("variant", base_variant), frame)  # how a variant key names an entry (a block's key holds it)
    brighter = scene.model_copy(update={"global_ambient": (0.3, 0.3, 0.3)})
    keys = {
        "scene data": cache.reference_key(brighter, model),
        "lighting model": cache.reference_key(scene, LightingModel.parse("phong/blinn-phong")),
        "extra defines": cache.reference_key(scene, model, CLAMP_AFTER_INTERPOLATION),
        "renderer settings": WorkerCache(Renderer(renderer.ctx, samples=4, programs=renderer.programs))
        .reference_key(scene, model),
    }
    variants = {
        "mistake": variant_key(scene, model, get_mistake("model-matrix-normals"), (360, 160), renderer.settings),
        "size": variant_key(scene, model, get_mistake("light-direction-reversed"), (180, 80), renderer.settings),
    }
    monkeypatch.setattr(references, "reference_version", lambda: "another reference")
    keys["reference version"] = cache.reference_key(scene, model)
    monkeypatch.undo()
    assert cache.reference_key(scene, model) == base
    for part, key in keys.items():
        assert key != base, part
        assert cache.store is not None and cache.store.get(("reference", key)) is None, part
    for part, key in variants.items():
        assert cache.store is not None and cache.store.get(("variant", key)) is None, part
    gl = references.describe(renderer.ctx)
    environments = {}
    for name in ("GL_RENDERER", "GL_VERSION", "GL_VENDOR"):
        monkeypatch.setattr(references, "describe", lambda ctx, name=name: {**gl, name: gl[name] + " (other)"})
        environments[name] = render_environment(renderer.ctx)
        monkeypatch.undo()
    monkeypatch.setattr(references, "__version__", "99.0")
    environments["grader version"] = render_environment(renderer.ctx)
    monkeypatch.undo()
    for name in ("GALLIVM_PERF", "LP_NATIVE_VECTOR_WIDTH", "LP_PERF"):  # how llvmpipe compiles
        monkeypatch.setenv(name, "other")
        environments[name] = render_environment(renderer.ctx)
        monkeypatch.undo()
    assert render_environment(renderer.ctx) == cache.store.environment
    for part, environment in environments.items():
        other = FrameStore(tmp_path, environment=environment)
        assert other.get(("reference", base)) is None and other.get(("variant", base_variant)) is None, part
    fresh = WorkerCache(renderer, FrameStore(tmp_path, environment=render_environment(renderer.ctx)))
    stored = fresh.store.get(("variant", base_variant)) if fresh.store is not None else None
    assert _same(fresh.frames[base], frame) and stored is not None and _same(stored, frame)  # unchanged: a hit


@pytest.mark.parametrize("damage", ["truncated", "flipped byte", "garbage", "empty", "other key"])
def test_a_damaged_entry_is_a_miss_and_is_removed(tmp_path, damage):
    store = FrameStore(tmp_path, environment=("env",))
    frame = _frame(40, 30)
    store.put(("k",), frame)
    path = store.path(("k",))
    data = bytearray(path.read_bytes())
    if damage == "truncated":
        data = data[: len(data) - 7]
    elif damage == "flipped byte":
        data[-100] ^= 0x10
    elif damage == "garbage":
        data = bytearray(b"\x00\xff" * 50)
    elif damage == "empty":
        data = bytearray()
    else:  # an entry of another key under this name (cannot happen but by a collision or a hand copy)
        store.put(("other",), frame)
        data = bytearray(store.path(("other",)).read_bytes())
    path.write_bytes(bytes(data))
    assert store.get(("k",)) is None
    assert not path.exists() and store.stats.removed_corrupt == 1
    store.put(("k",), frame)  # and the next grade stores it again
    back = store.get(("k",))
    assert back is not None and _same(back, frame)


_WRITER = """
import sys, numpy as np
from grader.engine.framestore import FrameStore
from grader.engine.render import Frame
store = FrameStore(sys.argv[1], environment=("env",))
value = float(sys.argv[2])
frame = Frame(np.full((300, 400, 4), value, np.float32), np.ones((300, 400), bool))
print("ready", flush=True)
sys.stdin.readline()
for _ in range(40):
    store.put(("same key",), frame)
"""


def test_two_processes_writing_the_same_key_leave_a_whole_entry(tmp_path):
    writers = [subprocess.Popen([sys.executable, "-c", _WRITER, str(tmp_path), value], stdin=subprocess.PIPE,
                                stdout=subprocess.PIPE, text=True) for value in ("0.25", "0.75")]
    for w in writers:
        assert w.stdout is not None and w.stdout.readline().strip() == "ready"
    for w in writers:  # both start writing together
        assert w.stdin is not None
        w.stdin.write("go\n")
        w.stdin.flush()
    reader = FrameStore(tmp_path, environment=("env",))
    while any(w.poll() is None for w in writers):
        frame = reader.get(("same key",))
        if frame is not None:  # every read is one writer's frame, whole
            values = np.unique(frame.colour)
            assert len(values) == 1 and float(values[0]) in (0.25, 0.75) and frame.coverage.all()
    assert [w.wait(60) for w in writers] == [0, 0]
    for w in writers:
        for stream in (w.stdin, w.stdout):
            if stream is not None:
                stream.close()
    assert reader.stats.removed_corrupt == 0
    final = reader.get(("same key",))
    assert final is not None and float(np.unique(final.colour)[0]) in (0.25, 0.75)
    assert [p.name for p in tmp_path.iterdir()] == [reader.path(("same key",)).name]  # no temporary files left


def test_the_store_stays_within_its_bound_removing_the_least_recently_used(tmp_path):
    frame = _frame(100, 100)
    probe = FrameStore(tmp_path / "probe", environment=("env",))
    probe.put(("size",), frame)
    entry = probe.size_bytes()
    store = FrameStore(tmp_path / "store", environment=("env",), max_bytes=10 * entry)
    for i in range(8):
        store.put(("k", i), frame)
        os.utime(store.path(("k", i)), (1000.0 + i, 1000.0 + i))  # an explicit age order
    assert store.get(("k", 0)) is not None  # a hit: now the most recently used of these eight
    for i in range(8, 11):  # the eleventh entry passes the bound: down to 80 % of it, the oldest first
        store.put(("k", i), frame)
    assert store.stats.evicted == 3 and store.count() == 8
    assert [store.get(("k", i)) is not None for i in range(11)] == [True, False, False, False] + [True] * 7, \
        "a recently read entry outlives older ones"
    for i in range(11, 40):
        store.put(("k", i), frame)
        assert store.size_bytes() <= store.max_bytes


def test_settings_off_default_and_bound(monkeypatch, tmp_path):
    monkeypatch.setenv("GRADER_CACHE_DIR", "off")
    assert cache_dir_setting(tmp_path) is None
    monkeypatch.setenv("GRADER_CACHE_DIR", "OFF")
    assert cache_dir_setting(tmp_path) is None
    monkeypatch.setenv("GRADER_CACHE_DIR", str(tmp_path / "here"))
    assert cache_dir_setting(None) == tmp_path / "here"
    monkeypatch.delenv("GRADER_CACHE_DIR")
    assert cache_dir_setting(tmp_path) == tmp_path
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert user_cache_dir() == tmp_path / "xdg" / "grader"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert user_cache_dir() == Path.home() / ".cache" / "grader"
    assert max_bytes_setting() == framestore.DEFAULT_MAX_MB * 2**20
    monkeypatch.setenv("GRADER_CACHE_MAX_MB", "12")
    assert max_bytes_setting() == 12 * 2**20
    for bad in ("0", "-3", "1.5", "lots"):
        monkeypatch.setenv("GRADER_CACHE_MAX_MB", bad)
        with pytest.raises(Exception, match="GRADER_CACHE_MAX_MB"):
            max_bytes_setting()


def test_an_unwritable_folder_makes_the_store_read_only_not_an_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    store = FrameStore(blocker / "cache", environment=("env",))
    store.put(("k",), _frame())
    assert store.get(("k",)) is None and store.stats.writes == 0


# --- grading through the store -------------------------------------------------------------------------------

ONE_SCENE = """title = "one scene of diffuse"
model = "gouraud"
[[scenes]]
scene = "diffuse-spheres"
"""


def _grade(cache: WorkerCache, assignment, case: str, monkeypatch) -> dict:
    from grader.grading.pipeline import GradeOptions, grade
    from grader.grading.submissions import load_submission
    from grader.interface.profiles import load_profile

    monkeypatch.setattr(references, "_local_cache", cache)  # what grade() uses in this process
    result = grade(load_submission(STUDENTS / "diffuse" / case), assignment, load_profile("uniforms"),
                   options=GradeOptions())
    data = result.to_dict()
    data.pop("duration_s")
    data.pop("timing")  # seconds (issue 12's time limits): not part of what a grade decides
    data["visible"].pop("duration_s")
    return {"result": data, "images": result.images}


def test_a_grade_from_a_warm_cache_is_the_grade_from_a_cold_one_and_warm_fills_all_it_needs(
        tmp_path, monkeypatch, renderer):
    """Cold: every frame rendered and stored. Warm (a new process's cache over the same folder): nothing rendered,
    the same result and images. `grader warm` (sandboxed workers) fills a folder with everything a grade of the
    assignment asks for, a wrong submission's diagnosis and model report included."""
    from grader.spec.assignments import load_assignment

    path = tmp_path / "one-scene.toml"
    path.write_text(ONE_SCENE)
    assignment = load_assignment(path)
    environment = render_environment(renderer.ctx)
    cold = WorkerCache(renderer, FrameStore(tmp_path / "graded", environment=environment))
    cold_results = {case: _grade(cold, assignment, case, monkeypatch) for case in
                    ("correct-uniforms", "light-direction-reversed")}
    assert cold_results["light-direction-reversed"]["result"]["scenes"][0]["diagnosis"]["mistake_id"] == \
        "light-direction-reversed"
    assert cold.store is not None and cold.store.stats.writes > 0 and cold.store.stats.hits == 0
    warm = WorkerCache(renderer, FrameStore(tmp_path / "graded", environment=environment))
    for case, expected in cold_results.items():
        assert _grade(warm, assignment, case, monkeypatch) == expected, case
    assert warm.store is not None and warm.store.stats.misses == 0 and warm.store.stats.writes == 0

    run = subprocess.run([sys.executable, "-m", "grader", "warm", "--assignment", str(path), "--cache-dir",
                          str(tmp_path / "warmed"), "--workers", "1"], capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stdout + run.stderr
    assert f"{len(list((tmp_path / 'warmed').glob('*.frame')))} entries written" in run.stdout
    assert "warm: 1/" in run.stderr  # ("already there" may count what another job of the run wrote first)
    warmed = WorkerCache(renderer, FrameStore(tmp_path / "warmed", environment=environment))
    for case, expected in cold_results.items():
        assert _grade(warmed, assignment, case, monkeypatch) == expected, case
    assert warmed.store is not None and warmed.store.stats.misses == 0 and warmed.store.stats.writes == 0
    again = subprocess.run([sys.executable, "-m", "grader", "warm", "-a", str(path), "--cache-dir",
                            str(tmp_path / "warmed")], capture_output=True, text=True, timeout=600)
    assert again.returncode == 0 and "0 entries written" in again.stdout, again.stdout + again.stderr


def test_warm_needs_an_assignment_or_all_and_a_cache(tmp_path):
    env = {**os.environ, "GRADER_CACHE_DIR": "off"}
    for args, says in [([], "--assignment"), (["-a", "diffuse", "--all"], "--assignment"),
                       (["-a", "diffuse"], "off"), (["-a", "no-such-assignment", "--cache-dir", str(tmp_path)],
                                                    "no-such-assignment")]:
        run = subprocess.run([sys.executable, "-m", "grader", "warm", *args], capture_output=True, text=True,
                             timeout=120, env=env)
        assert run.returncode == 2 and says in run.stdout + run.stderr, (args, run.stdout + run.stderr)


def test_no_cache_grades_without_touching_the_folder(tmp_path):
    env = {**os.environ, "GRADER_CACHE_DIR": str(tmp_path / "cache")}
    started = time.perf_counter()
    run = subprocess.run([sys.executable, "-m", "grader", "grade", str(STUDENTS / "ambient" / "correct-pv227"),
                          "--assignment", "ambient", "--no-cache"], capture_output=True, text=True, timeout=300,
                         env=env, cwd=REPO)
    assert run.returncode == 0, run.stdout + run.stderr
    assert not (tmp_path / "cache").exists(), f"--no-cache wrote a cache ({time.perf_counter() - started:.1f} s)"
    run = subprocess.run([sys.executable, "-m", "grader", "grade", str(STUDENTS / "ambient" / "correct-pv227"),
                          "--assignment", "ambient"], capture_output=True, text=True, timeout=300, env=env, cwd=REPO)
    assert run.returncode == 0 and len(list((tmp_path / "cache").glob("*.frame"))) > 0, run.stdout + run.stderr


def test_open_store_follows_the_setting(monkeypatch, tmp_path, renderer):
    monkeypatch.setenv("GRADER_CACHE_DIR", "off")
    assert open_store(renderer.ctx) is None
    monkeypatch.setenv("GRADER_CACHE_DIR", str(tmp_path))
    store = open_store(renderer.ctx)
    assert store is not None and store.directory == tmp_path
    monkeypatch.delenv("GRADER_CACHE_DIR")
    store = open_store(renderer.ctx, default=tmp_path / "service")
    assert store is not None and store.directory == tmp_path / "service"


def test_the_service_puts_its_cache_in_its_data_folder_unless_told(tmp_path, monkeypatch):
    from grader.service.config import Settings

    monkeypatch.delenv("GRADER_CACHE_DIR", raising=False)
    settings = Settings(data_dir=tmp_path / "data")
    assert settings.render_cache_dir == tmp_path / "data" / "render-cache"
    assert settings.render_cache_env() == {"GRADER_CACHE_DIR": str(tmp_path / "data" / "render-cache"),
                                           "GRADER_CACHE_MAX_MB": "2048"}
    assert Settings(data_dir=tmp_path, cache_dir="off").render_cache_env()["GRADER_CACHE_DIR"] == "off"
    monkeypatch.setenv("GRADER_CACHE_DIR", str(tmp_path / "elsewhere"))
    monkeypatch.setenv("GRADER_CACHE_MAX_MB", "64")
    from_env = Settings(data_dir=tmp_path)
    assert from_env.render_cache_dir == tmp_path / "elsewhere" and from_env.cache_max_mb == 64


def test_named_arrays_read_back_bit_identical_and_a_damaged_or_other_kind_of_entry_is_a_miss(tmp_path):
    store = FrameStore(tmp_path, environment=("env",))
    rng = np.random.default_rng(4)
    arrays = {"box": np.array([1, 5, 2, 9], np.int64), "floor": rng.random((4, 7), dtype=np.float32) - 0.5,
              "coverage": rng.random((4, 7)) < 0.5, "empty": np.zeros(0, np.int64)}
    arrays["floor"][0, 0] = -0.0
    store.put_arrays(("a", 1), arrays)
    back = store.get_arrays(("a", 1))
    assert back is not None and list(back) == list(arrays)
    for name, a in arrays.items():
        assert back[name].dtype == a.dtype and back[name].shape == a.shape and back[name].tobytes() == a.tobytes()
    store.put(("f", 1), _frame())
    assert store.get(("a", 1)) is None and store.get_arrays(("f", 1)) is None  # never read as the other kind
    with pytest.raises(ValueError, match="object"):
        store.put_arrays(("a", 2), {"bad": np.array([object()])})
    path = store.path(("a", 1))
    data = bytearray(path.read_bytes())
    data[-3] ^= 0xFF
    path.write_bytes(bytes(data))
    assert store.get_arrays(("a", 1)) is None and not path.exists()  # the CRC catches it; the entry is removed


def test_a_reference_is_known_by_its_key_in_every_process_rendered_or_read(tmp_path, renderer):
    """WorkerCache.reference names its frames by their key (the key determines the pixels): the digest that the
    data derived from a reference is stored under is the same in a process that rendered it and in one that read
    it, without hashing a pixel; another key, another digest; a frame made elsewhere is digested by its pixels."""
    scene = resolve_scene("specular-spheres")
    environment = render_environment(renderer.ctx)
    first = WorkerCache(renderer, FrameStore(tmp_path, environment=environment))
    rendered = first.reference(scene, scene.default_model)
    first.flush()
    again = WorkerCache(renderer, FrameStore(tmp_path, environment=environment)).reference(scene, scene.default_model)
    assert again is not rendered and np.array_equal(again.colour, rendered.colour)
    assert again.digest() == rendered.digest() and rendered.digest().startswith("named ")
    other = [m for m in all_models(scene.effects) if m != scene.default_model][0]
    assert first.reference(scene, other).digest() != rendered.digest()
    copy = Frame(rendered.colour.copy(), rendered.coverage.copy())
    assert not copy.digest().startswith("named ") and copy.digest() == Frame(copy.colour, copy.coverage).digest()


def test_a_fresh_process_diagnoses_from_stored_variant_blocks_without_reading_a_variant_frame(
        tmp_path, renderer):
    """diagnose keeps where each variant differs from the reference (the variant's block there) next to the
    frames: a new cache over the same folder gives the same diagnosis without reading a variant frame, and a
    different reference is a miss, never a wrong bound."""
    from grader.grading.diagnosis import _applicable, diagnose
    from grader.grading.mistakes import render_mistake
    from grader.grading.references import ArraysMap, FrameMap

    scene = resolve_scene("multiple-lights")
    model = scene.default_model
    environment = render_environment(renderer.ctx)
    ref = renderer.render_reference(scene, model)
    student = render_mistake(renderer, scene, model, get_mistake("global-ambient-missing"))

    def run(reference: Frame) -> tuple[dict | None, FrameMap, ArraysMap]:
        store = FrameStore(tmp_path, environment=environment)
        frames, differences = FrameMap(store, "variant"), ArraysMap(store, "variant-difference")
        found = diagnose(renderer, scene, model, student, threshold=0.02, reference_frame=reference, cache=frames,
                         differences=differences)
        return (found.to_dict() if found else None), frames, differences

    def heads(differences: ArraysMap) -> int:
        return sum(1 for key in differences if key[-1] == "head")

    first, frames, differences = run(ref)
    applicable = len(_applicable(scene, model, MISTAKES))
    assert first is not None and first["mistake_id"] == "global-ambient-missing"
    assert len(frames) == heads(differences) == applicable
    second, frames, differences = run(ref)
    assert second == first
    # the variants' differences, no variant frame; a block only where the floor did not rule its variant out
    assert heads(differences) == applicable and len(frames) == 0
    assert 0 < len(differences) - applicable < applicable
    moved = Frame(ref.colour.copy(), ref.coverage)
    moved.colour[ref.coverage.nonzero()[0][0], ref.coverage.nonzero()[1][0], 0] += 0.5
    third, frames, differences = run(moved)
    assert len(frames) == applicable  # another reference: every difference found again from the frames
    assert third is not None and third["mistake_id"] == "global-ambient-missing"
