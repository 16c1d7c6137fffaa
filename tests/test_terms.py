"""The lighting-term decomposition (grader.grading.terms, docs/terms.md) on real GL: the terms add up to the
reference, the fit is exact where it can be, correct images blame nothing, and each mistake that changes one
term -- the library's variants and mistakes the library does not know -- is blamed on that term."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

from grader.engine.render import Frame, Renderer
from grader.grading import visibility
from grader.grading.mistakes import get_mistake, render_mistake
from grader.grading.pipeline import GradeOptions, grade
from grader.grading.submissions import load_submission
from grader.grading.terms import (
    CONSISTENT,
    TermImages,
    box_least_squares,
    decompose,
    erode,
    explain,
    render_terms,
    scene_terms,
)
from grader.imaging.compare import DEFAULT_THRESHOLD
from grader.imaging.images import load_png
from grader.interface.profiles import load_profile
from grader.spec.assignments import Assignment, resolve_assignment
from grader.spec.scene import resolve_scene

CASES = Path(__file__).resolve().parent / "terms_cases"
THRESHOLD = DEFAULT_THRESHOLD

#: Library mistakes that change one lighting term, on their diagnosis target scene (tests/test_mistakes.py), and
#: the term kind the decomposition must blame first. docs/terms.md lists every mistake, these and the others.
ONE_TERM = {
    "specular-not-gated": ("backlit-spheres", "specular-ungated"),
    "no-clamp-diffuse": ("ambient-diffuse-spheres", "diffuse-back"),
    "light-direction-reversed": ("diffuse-spheres", "diffuse"),
    "reflect-wrong-sign": ("specular-spheres", "specular"),
    "eye-vector-reversed": ("per-pixel-pawns", "specular"),
    "eye-at-origin": ("per-pixel-pawns", "specular"),
    "phong-instead-of-blinn-phong": ("per-pixel-pawns", "specular"),
    "blinn-phong-instead-of-phong": ("specular-spheres", "specular"),
    "specular-diffuse-colour": ("per-pixel-pawns", "specular"),
    "global-ambient-missing": ("ambient-spheres", "ambient"),
    "spot-on-ambient": ("spot-light-pawns", "ambient"),
    "first-light-only": ("multiple-lights", "diffuse"),
    # changes of the highlight's shape, not of its share: the specular term's shape columns, the undefined pow()
    "shininess-ignored": ("specular-spheres", "specular"),
    "half-vector-not-normalized": ("per-pixel-pawns", "specular"),
    "no-clamp-specular": ("specular-spheres", "specular"),
}

#: Mistakes the library does not know (tests/terms_cases/, each the multiple-lights corpus solution with one
#: change), graded on the multiple-lights assignment: on each scene, what must be blamed first (None: nothing).
NOT_IN_LIBRARY = {
    "ambient-times-n-dot-l": {"multiple-lights": "ambient", "multiple-lights-spheres": "ambient",
                              "multiple-lights-backlit": "ambient"},
    "specular-light-diffuse-colour": {"multiple-lights-spheres": "specular", "multiple-lights-backlit": "specular"},
    "spot-without-exponent": {"multiple-lights": "diffuse-2"},
    "attenuation-twice": {"multiple-lights": ("diffuse-1", "diffuse-2", "specular-1", "specular-2"),
                          "multiple-lights-spheres": ("diffuse-2", "specular-2"),
                          "multiple-lights-backlit": ("diffuse-1", "specular-1")},
}

_renderer: list[Renderer] = []


def renderer() -> Renderer:
    if not _renderer:
        _renderer.append(Renderer())
    return _renderer[0]


def _frames(scene_name: str, mistake_id: str | None = None):
    scene = resolve_scene(scene_name)
    ref = renderer().render_reference(scene)
    stu = ref if mistake_id is None else render_mistake(renderer(), scene, scene.default_model, get_mistake(mistake_id))
    return scene, ref, stu


@pytest.mark.parametrize("scene_name", ["ads-pawns", "multiple-lights", "spot-light-pawns", "attenuation",
                                        "flat-spheres", "backlit-spheres"])
def test_the_reference_is_the_clamped_sum_of_its_terms(scene_name: str):
    scene, ref, _ = _frames(scene_name)
    images = render_terms(renderer(), scene, scene.default_model, (scene.image.width, scene.image.height))
    assert [t.id for t in images.terms] == [t.id for t in scene_terms(scene)]
    error = np.abs(images.total - ref.rgb).max(axis=2)[ref.coverage]
    if scene.default_model.shading.value == "gouraud":
        # the reference clamps each vertex's colour before interpolating: where a vertex's sum exceeds 1 the
        # interpolated sum of the terms is brighter (the fit leaves those pixels out)
        assert np.mean(error < CONSISTENT) > 0.75
    else:
        assert error.max() < 1e-5
    # counterparts are light where the reference has none: they do not take part in the sum
    for term in images.terms:
        if term.counterpart:
            assert images.image(term.id).max() > 0, term.id  # each of these scenes has a far side


@pytest.mark.parametrize("scene_name, conventions", [
    ("lighting-maps", {}), ("textured-checker", {}), ("backlit-spheres", {"specular_gating": "none"}),
    ("spot-smooth-pawns", {"spot_edge": "smooth"}), ("two-sided-planes", {"two_sided": True})])
def test_terms_sum_to_the_reference_with_textures_and_under_conventions(scene_name: str, conventions: dict):
    """The term renders multiply by the lighting maps and follow the assignment's conventions as the reference
    does: their sum is the reference, and the reference blames nothing."""
    from grader.spec.conventions import Conventions

    scene = resolve_scene(scene_name)
    model = scene.default_model.model_copy(update={"conventions": Conventions(**conventions)})
    ref = renderer().render_reference(scene, model)
    images = render_terms(renderer(), scene, model, (scene.image.width, scene.image.height))
    error = np.abs(np.clip(images.total, 0, 1) - ref.rgb).max(axis=2)[ref.coverage]
    if model.shading.value == "gouraud":
        assert np.mean(error < CONSISTENT) > 0.75
    else:
        assert error.max() < 1e-5, error.max()
    report = decompose(renderer(), scene, model, ref, ref, threshold=THRESHOLD)
    assert report.blamed == [], report.blamed


def test_box_least_squares_finds_the_bounded_minimum():
    rng = np.random.default_rng(1)
    for _ in range(20):
        A = rng.normal(size=(40, 3))
        y = rng.normal(size=40)
        lower, upper = np.array([0.0, -0.5, 0.0]), np.array([np.inf, 0.5, 2.0])
        a = box_least_squares(A.T @ A, A.T @ y, lower, upper)
        best = np.sum((A @ a - y) ** 2)
        grid = itertools.product(np.linspace(0, 3, 31), np.linspace(-0.5, 0.5, 21), np.linspace(0, 2, 21))
        assert all(best <= np.sum((A @ np.array(g) - y) ** 2) + 1e-9 for g in grid)
        assert np.all(a >= lower - 1e-12) and np.all(a <= upper + 1e-12)


def test_erode_keeps_pixels_whose_neighbours_are_all_set():
    mask = np.zeros((6, 6), bool)
    mask[1:5, 1:5] = True
    assert erode(mask).sum() == 4 and erode(mask)[2:4, 2:4].all()


@pytest.mark.parametrize("scene_name", ["ambient-spheres", "ambient-diffuse-spheres", "specular-spheres",
                                        "per-pixel-pawns", "spot-light-pawns", "attenuation", "multiple-lights",
                                        "scaled-spheres-gouraud", "flat-spheres"])
def test_the_reference_itself_blames_nothing(scene_name: str):
    scene, ref, stu = _frames(scene_name)
    report = decompose(renderer(), scene, scene.default_model, stu, ref, threshold=THRESHOLD)
    assert report.blamed == [] and report.unexplained_fraction == 0.0
    assert all(f.verdict in ("as reference", "absent", "not seen") for f in report.terms)
    assert report.fitted_pixels > 1000


@pytest.mark.parametrize("mistake_id", sorted(ONE_TERM))
def test_a_library_mistake_that_changes_one_term_is_blamed_on_it(mistake_id: str):
    scene_name, kind = ONE_TERM[mistake_id]
    scene, ref, stu = _frames(scene_name, mistake_id)
    report = decompose(renderer(), scene, scene.default_model, stu, ref, threshold=THRESHOLD)
    assert report.blamed, report.summary()
    first = next(f for f in report.terms if f.term.id == report.blamed[0])
    assert first.term.kind == kind, report.summary()
    if mistake_id == "global-ambient-missing":  # 0.15 of 0.2 of the ambient light is the lights' (the scene)
        assert first.verdict == "scaled" and first.share == pytest.approx(0.75, abs=0.02)
    if mistake_id == "specular-not-gated":
        assert first.verdict == "extra" and report.blamed == ["specular-ungated-0"]
    if mistake_id == "no-clamp-diffuse":
        assert first.verdict == "negative" and first.share is not None and first.share < -0.5
    if mistake_id == "light-direction-reversed":
        assert report.blamed == ["diffuse-0", "diffuse-back-0"] and first.verdict == "missing"
    if mistake_id in ("shininess-ignored", "half-vector-not-normalized"):
        assert first.verdict == "reshaped" and "broader" in first.sentence, first.sentence
    if mistake_id == "shininess-ignored":  # the lobe of exponent 1, as bright at its peak: nothing else changed
        assert set(report.blamed) <= {"specular-0", "residual"} and first.share == pytest.approx(1.0, abs=0.05)
    if mistake_id == "no-clamp-specular":  # black where R.V < 0 (llvmpipe: pow(x < 0, s) is NaN, clamped to 0)
        assert first.verdict == "undefined" and report.blamed == ["specular-0"], report.summary()
    if mistake_id == "first-light-only":
        assert {"diffuse-1", "diffuse-2", "specular-1", "specular-2"} <= set(report.blamed)
        assert not {"diffuse-0", "specular-0"} & set(report.blamed)


def _only(assignment: Assignment, scene: str) -> Assignment:
    entries = [entry.model_dump() for entry, s in assignment.loaded_scenes if s.name == scene]
    return Assignment.model_validate({**assignment.model_dump(), "scenes": entries, "base_dir": assignment.base_dir})


@pytest.mark.parametrize("case", sorted(NOT_IN_LIBRARY))
def test_a_mistake_the_library_does_not_know_is_blamed_on_its_term(case: str):
    assignment = resolve_assignment("multiple-lights")
    result = grade(load_submission(CASES / case), assignment, load_profile("pv227"),
                   options=GradeOptions(images=False, match_model=False, diagnose=True, terms="all"))
    assert result.status == "graded"
    for scene in result.scenes:
        blamed = scene["terms"]["blamed"]
        expected = NOT_IN_LIBRARY[case].get(scene["name"])
        assert scene["diagnosis"] is None, scene["diagnosis"]  # no known mistake explains it
        if expected is None:
            continue
        options = (expected,) if isinstance(expected, str) else expected
        assert blamed and (blamed[0] in options or blamed[0].split("-")[0] in options), (scene["name"], blamed)
        if isinstance(expected, tuple):  # every blamed term is one of the changed light's
            assert set(blamed) - {"residual"} <= set(options), (scene["name"], blamed)


def test_nan_pixels_and_silhouettes_are_left_out_of_the_fit():
    scene, ref, _ = _frames("per-pixel-pawns")
    colour = ref.colour.copy()
    ys, xs = np.nonzero(erode(ref.coverage))
    colour[ys[:400], xs[:400], :3] = np.nan  # a NaN island, as an undefined pow() leaves
    student = Frame(colour, ref.coverage.copy())
    report = decompose(renderer(), scene, scene.default_model, student, ref, threshold=THRESHOLD)
    assert report.blamed == []
    clean = decompose(renderer(), scene, scene.default_model, ref, ref, threshold=THRESHOLD)
    assert report.fitted_pixels <= clean.fitted_pixels - 400
    assert clean.fitted_pixels < int(np.count_nonzero(ref.coverage))  # the eroded coverage


def test_a_scaled_and_a_recoloured_term_are_measured():
    scene, ref, _ = _frames("ads-pawns")
    images = render_terms(renderer(), scene, scene.default_model, (scene.image.width, scene.image.height))
    parts = {t.id: images.image(t.id) for t in images.terms if not t.counterpart}
    tint = np.array([1.0, 0.5, 0.5], np.float32)
    rgb = np.clip(parts["ambient"] + 0.5 * parts["diffuse-0"] + parts["specular-0"] * tint, 0.0, 1.0)
    colour = np.concatenate([rgb, np.ones((*rgb.shape[:2], 1), np.float32)], axis=2)
    report = explain(Frame(colour, ref.coverage), ref, images, threshold=THRESHOLD)
    by_id = {f.term.id: f for f in report.terms}
    assert by_id["diffuse-0"].verdict == "scaled" and by_id["diffuse-0"].share == pytest.approx(0.5, abs=0.02)
    assert by_id["specular-0"].verdict == "coloured"
    assert by_id["specular-0"].channels[0] == pytest.approx(1.0, abs=0.05)
    assert by_id["specular-0"].channels[1] == pytest.approx(0.5, abs=0.05)
    assert by_id["ambient"].verdict == "as reference" and not report.residual_flagged
    png, _ = load_png(report.residual_png())
    assert png.shape[:2] == ref.rgb.shape[:2]


def test_a_hidden_scene_shows_no_terms_to_a_student():
    terms = {"terms": [], "blamed": ["ambient"], "summary": "ambient missing"}
    record = {"status": "graded", "assignment": "a", "profile": "pv227", "score": 50.0,
              "scenes": [{"name": "v", "score": 100.0, "weight": 1.0, "visibility": "visible", "terms": terms},
                         {"name": "h", "score": 0.0, "weight": 1.0, "visibility": "hidden", "terms": terms}]}

    class Choice:  # what student_result reads of an assignment
        hidden_scene_count, hidden_view, hidden_release, hidden_pass_score = 1, "scores", None, 100.0

        @staticmethod
        def hidden_released(now):
            return True

    view = visibility.student_result(record, Choice())
    assert view["scenes"][0]["terms"] == terms and "terms" not in view["scenes"][1]
    assert "ambient missing" not in str(view["scenes"][1])


def test_a_scene_without_terms_has_nothing_to_decompose():
    with pytest.raises(ValueError, match="nothing to decompose"):
        TermImages.of({}, [])


def test_docs_field_table_is_generated_from_the_model():
    from grader.grading.result import terms_table

    text = (Path(__file__).resolve().parent.parent / "docs" / "terms.md").read_text(encoding="utf-8")
    assert terms_table() in text, "docs/terms.md's field table drifted: regenerate it (see the comment above it)"


def test_nan_where_the_cosine_is_negative_is_an_undefined_pow_and_a_black_image_is_not():
    """Per-pixel Phong: a student NaN exactly where light 0's R.V < 0 under the gate (what an unclamped pow()
    leaves on a float target) is `undefined`, blamed on the specular alone; a student black everywhere is not
    (its black pixels are not where the cosine is negative)."""
    from grader.spec.scene import LightingModel

    scene = resolve_scene("specular-spheres")
    model = LightingModel.parse("phong/phong")
    ref = renderer().render_reference(scene, model)
    images = render_terms(renderer(), scene, model, (scene.image.width, scene.image.height))
    area = images.undefined[0] & ref.coverage
    assert area.sum() > 1000  # the lit half facing away from the mirror direction
    colour = ref.colour.copy()
    colour[area, :3] = np.nan
    report = explain(Frame(colour, ref.coverage), ref, images, threshold=THRESHOLD)
    first = next(f for f in report.terms if f.term.id == "specular-0")
    assert report.blamed == ["specular-0"] and first.verdict == "undefined", report.summary()
    assert "clamp" in first.sentence and "pow()" in first.sentence
    black = ref.colour.copy()
    black[..., :3] = 0.0
    report = explain(Frame(black, ref.coverage), ref, images, threshold=THRESHOLD)
    assert all(f.verdict != "undefined" for f in report.terms), report.summary()


@pytest.mark.parametrize("lobe, verdict, word", [("specular-0", "scaled", None),
                                                 ("specular-broad-0", "reshaped", "broader"),
                                                 ("specular-narrow-0", "reshaped", "narrower")])
def test_a_highlight_of_another_exponent_is_reshaped_and_a_scaled_one_is_not(lobe: str, verdict: str, word):
    """The student's highlight is the reference's lobe at half its share, or the lobe of exponent 1 or 4 x the
    shininess: only the last two are `reshaped` (share: the peak, 1 for a lobe as bright at its peak)."""
    scene, ref, _ = _frames("per-pixel-pawns")
    images = render_terms(renderer(), scene, scene.default_model, (scene.image.width, scene.image.height))
    share = 0.5 if verdict == "scaled" else 1.0
    rgb = np.clip(images.image("ambient") + images.image("diffuse-0") + share * images.image(lobe), 0.0, 1.0)
    colour = np.concatenate([rgb, np.ones((*rgb.shape[:2], 1), np.float32)], axis=2)
    report = explain(Frame(colour, ref.coverage), ref, images, threshold=THRESHOLD)
    first = next(f for f in report.terms if f.term.id == "specular-0")
    assert report.blamed[0] == "specular-0" and first.verdict == verdict, report.summary()
    assert first.share == pytest.approx(share, abs=0.1)
    if word:
        assert word in first.sentence, first.sentence


def test_the_active_set_minimum_is_coordinate_descents():
    """box_least_squares solves well-conditioned problems by an active set (exact); it agrees with the coordinate
    descent it falls back on, bounds met, on problems whose minimum sits on several bounds."""
    from grader.grading import terms

    rng = np.random.default_rng(7)
    for _ in range(60):
        k = int(rng.integers(1, 9))
        A = rng.normal(size=(60, k))
        y = rng.normal(size=60) * 3
        lower = rng.choice([0.0, -1.5, -0.2], size=k)
        upper = rng.choice([0.3, 1.5, 8.0], size=k)
        gram, rhs = A.T @ A, A.T @ y
        active = terms._active_set(gram, rhs, lower, upper)
        assert active is not None
        a = np.clip(np.zeros(k), lower, upper)
        for _ in range(20000):  # coordinate descent to convergence
            before = a.copy()
            for j in range(k):
                a[j] = min(max((rhs[j] - gram[j] @ a + gram[j, j] * a[j]) / gram[j, j], lower[j]), upper[j])
            if np.abs(a - before).max() < 1e-13:
                break
        assert np.all(active >= lower) and np.all(active <= upper)
        assert np.allclose(active, a, atol=1e-7), (active, a)
        assert np.allclose(box_least_squares(gram, rhs, lower, upper), a, atol=1e-7)


@pytest.mark.parametrize("mistake_id", ["shininess-ignored", "first-light-only",
                                        "no-clamp-diffuse", "specular-diffuse-colour"])
def test_skipping_candidates_by_their_lower_bound_chooses_as_fitting_every_one(mistake_id: str, monkeypatch):
    """The selection fits a candidate only when its lower bound (_lower_bound) does not rule it out (the single
    terms first, or a reshape first when its bound is the lowest: then a single term only if it could stop it):
    the report is the one of fitting every candidate, share for share; and each bound is below the candidate's
    error."""
    from grader.grading import terms

    scene_name, _ = ONE_TERM[mistake_id]
    scene, ref, stu = _frames(scene_name, mistake_id)
    images = render_terms(renderer(), scene, scene.default_model, (scene.image.width, scene.image.height))
    fitted: list[tuple[tuple[tuple[int, ...], tuple[int, ...]], float]] = []
    bounds: dict[tuple[tuple[int, ...], tuple[int, ...]], float] = {}
    fit_subset, lower_bound = terms._fit_subset, terms._lower_bound

    def counted_fit(problems, grey, colour, *args, **kwargs):
        out = fit_subset(problems, grey, colour, *args, **kwargs)
        fitted.append(((tuple(grey), tuple(colour)), out[1]))
        return out

    def recorded_bound(problems, grey, start, colour=()):
        bounds[(tuple(grey), tuple(colour))] = value = lower_bound(problems, grey, start, colour)
        return value

    monkeypatch.setattr(terms, "_fit_subset", counted_fit)
    monkeypatch.setattr(terms, "_lower_bound", recorded_bound)
    pruned = explain(stu, ref, images, threshold=THRESHOLD)
    pruned_fits = len(fitted)
    if mistake_id != "shininess-ignored":  # its selection ends before the per-channel step
        assert any(colour for _, colour in bounds), "no per-channel candidate was bounded"
    for key, error in fitted:
        if key in bounds:
            assert bounds[key] <= error + 1e-9 * max(error, 1.0), (key, bounds[key], error)
    monkeypatch.setattr(terms, "_lower_bound", lambda problems, grey, start, colour=(): -np.inf)  # rules nothing out
    fitted.clear()
    every = explain(stu, ref, images, threshold=THRESHOLD)
    assert pruned_fits < len(fitted)  # the bounds did skip candidates
    assert [(f.term.id, f.verdict, f.share, f.channels) for f in pruned.terms] == \
        [(f.term.id, f.verdict, f.share, f.channels) for f in every.terms]
    assert np.array_equal(pruned.residual_map, every.residual_map)


def test_stored_term_images_are_the_rendered_ones_and_a_new_process_draws_none(tmp_path, monkeypatch):
    """render_terms stores a scene's stacked term images in the render cache; a new process's cache over the
    same folder reads them back bit for bit without drawing, and an entry that does not fit the scene's terms
    is drawn again, never used."""
    from grader.engine.framestore import FrameStore
    from grader.grading import terms
    from grader.grading.references import ArraysMap, render_environment

    scene = resolve_scene("backlit-spheres")  # with an undefined-pow mask per light
    model, size = scene.default_model, (scene.image.width, scene.image.height)
    environment = render_environment(renderer().ctx)
    monkeypatch.setattr(terms, "_CACHE", {})
    first = render_terms(renderer(), scene, model, size, ArraysMap(FrameStore(tmp_path, environment=environment),
                                                                   "term-images"))
    assert first.undefined
    monkeypatch.setattr(terms, "_CACHE", {})  # a new process: nothing in memory
    store = FrameStore(tmp_path, environment=environment)

    def no_drawing(*args, **kwargs):
        raise AssertionError("drew a term image the cache holds")

    with monkeypatch.context() as m:
        m.setattr(renderer(), "draw_objects", no_drawing)
        again = render_terms(renderer(), scene, model, size, ArraysMap(store, "term-images"))
    assert store.stats.hits == 1 and store.stats.misses == 0
    assert again.terms == first.terms and sorted(again.undefined) == sorted(first.undefined)
    for name in ("stack", "finite", "total"):
        assert np.array_equal(getattr(again, name), getattr(first, name)), name
    assert all(np.array_equal(again.undefined[k], first.undefined[k]) for k in first.undefined)

    stored = ArraysMap(FrameStore(tmp_path, environment=environment), "term-images")
    wrong = {**first.arrays(), "stack": first.stack[:-1]}  # one term short: another scene's, or damaged
    assert TermImages.of_arrays(wrong, first.terms) is None
    monkeypatch.setattr(terms, "_CACHE", {})
    full_key = ((terms.scene_digest(scene), str(model), tuple(size), renderer().settings,
                 terms.reference_version()), terms._TERMS_CODE)
    stored[full_key] = wrong
    redrawn = render_terms(renderer(), scene, model, size, ArraysMap(FrameStore(tmp_path, environment=environment),
                                                                     "term-images"))
    assert np.array_equal(redrawn.stack, first.stack)


def test_a_stored_layout_is_all_a_new_process_reads_and_the_fit_is_the_same(tmp_path, monkeypatch):
    """render_terms with the reference a student is fitted against also stores the images' layout for it (by the
    frame's digest) and their head: a new process reads those two, neither the stack nor a drawing, and explains
    a wrong image exactly as from the drawn images. A layout that does not fit the reference (another frame's,
    or damaged) is not used: the stack is read and laid out again."""
    from grader.engine.framestore import FrameStore
    from grader.grading import terms
    from grader.grading.references import ArraysMap, render_environment

    scene = resolve_scene("backlit-spheres")  # with an undefined-pow mask per light
    model, size = scene.default_model, (scene.image.width, scene.image.height)
    environment = render_environment(renderer().ctx)
    ref = renderer().render_reference(scene, model)
    student = render_mistake(renderer(), scene, model, get_mistake("shininess-ignored"))
    monkeypatch.setattr(terms, "_CACHE", {})
    drawn = render_terms(renderer(), scene, model, size)
    want = explain(student, ref, drawn, threshold=THRESHOLD)
    monkeypatch.setattr(terms, "_CACHE", {})
    render_terms(renderer(), scene, model, size, ArraysMap(FrameStore(tmp_path, environment=environment),
                                                           "term-images"), ref)
    monkeypatch.setattr(terms, "_CACHE", {})  # a new process: nothing in memory
    store = FrameStore(tmp_path, environment=environment)
    read: list[str] = []
    original = FrameStore.get_arrays

    def recorded(self, key):
        read.append("layout" if "layout" in key[1] else "head" if key[1][-1] == "head" else "stack")
        return original(self, key)

    def no_drawing(*args, **kwargs):
        raise AssertionError("drew a term image the cache holds")

    with monkeypatch.context() as m:
        m.setattr(renderer(), "draw_objects", no_drawing)
        m.setattr(FrameStore, "get_arrays", recorded)
        lazy = render_terms(renderer(), scene, model, size, ArraysMap(store, "term-images"), ref)
    assert sorted(read) == ["head", "layout"] and lazy.stack is None
    got = explain(student, ref, lazy, threshold=THRESHOLD)
    assert got.to_dict() == want.to_dict() and np.array_equal(got.residual_map, want.residual_map)
    assert sorted(lazy.undefined) == sorted(drawn.undefined)
    with pytest.raises(RuntimeError, match="stack was not read"):
        lazy.image(lazy.terms[0].id)

    moved = Frame(ref.colour.copy(), ref.coverage.copy())
    moved.coverage[ref.coverage.nonzero()[0][0], ref.coverage.nonzero()[1][0]] = False  # one pixel fewer
    layouts = ArraysMap(FrameStore(tmp_path, environment=environment), "term-images")
    full_key = ((terms.scene_digest(scene), str(model), tuple(size), renderer().settings,
                 terms.reference_version()), terms._TERMS_CODE)
    layouts[(*full_key, "layout", moved.digest())] = layouts[(*full_key, "layout", ref.digest())]  # N too many
    monkeypatch.setattr(terms, "_CACHE", {})
    again = render_terms(renderer(), scene, model, size, layouts, moved)
    assert again.stack is not None  # the stack, laid out for `moved` itself
    assert explain(student, moved, again, threshold=THRESHOLD).to_dict() == \
        explain(student, moved, drawn, threshold=THRESHOLD).to_dict()
