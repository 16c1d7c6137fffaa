"""The library of known mistakes (variants of the reference) and the diagnosis, on real GL."""

from __future__ import annotations

import re

import numpy as np
import pytest

from grader.engine.render import Frame
from grader.engine.shaders import REFERENCE_DIR, reference_defines
from grader.grading.diagnosis import Diagnosis, diagnose, match_model, variant_frame
from grader.grading.mistakes import (
    MISTAKES,
    MISTAKES_BY_ID,
    applicable_mistakes,
    get_mistake,
    render_mistake,
    variant_key,
)
from grader.imaging.compare import DEFAULT_THRESHOLD, compare, score_scene
from grader.spec.conventions import LECTURE, Conventions
from grader.spec.scene import LightingModel, Shading, SpecularModel, parse_scene, resolve_scene

#: The built-in scene on which each mistake is measured and diagnosed (under the scene's own model; a
#: mistake that exists under a lighting convention only: the scene and the conventions).
TARGETS: dict[str, str | tuple[str, Conventions]] = {
    "no-fragment-renormalize": "coarse-sphere",
    "no-vertex-renormalize": "scaled-spheres-gouraud",
    "model-matrix-normals": "normal-matrix",
    "phong-instead-of-blinn-phong": "per-pixel-pawns",
    "blinn-phong-instead-of-phong": "specular-spheres",
    "gouraud-instead-of-phong": "per-pixel-pawns",
    "flat-instead-of-gouraud": "diffuse-spheres",
    "specular-not-gated": "backlit-spheres",
    "no-clamp-diffuse": "ambient-diffuse-spheres",
    "no-clamp-specular": "specular-spheres",
    "light-in-eye-space": "point-light-pawns",
    "light-direction-reversed": "diffuse-spheres",
    "reflect-wrong-sign": "specular-spheres",
    "eye-vector-reversed": "per-pixel-pawns",
    "eye-at-origin": "per-pixel-pawns",
    "directional-as-point": "diffuse-spheres",
    "spot-angle-vs-cosine": "spot-light-pawns",
    "spot-inverted": "spot-light-pawns",
    "spot-on-ambient": "spot-light-pawns",
    "no-attenuation": "attenuation",
    "attenuation-linear-d": "attenuation",
    "half-vector-not-normalized": "per-pixel-pawns",
    "shininess-ignored": "specular-spheres",
    "specular-diffuse-colour": "per-pixel-pawns",
    "global-ambient-missing": "ambient-spheres",
    "first-light-only": "multiple-lights",
    "specular-gated": ("backlit-spheres", Conventions(specular_gating="none")),
    "spot-hard-edge": ("spot-smooth-pawns", Conventions(spot_edge="smooth")),
    "vertex-renormalized": ("normal-matrix-coarse", Conventions(renormalize="fragment")),
    "one-sided-lighting": ("two-sided-planes", Conventions(two_sided=True)),
}


def target(mistake_id: str) -> tuple[str, Conventions]:
    """(scene name, conventions) of a mistake's target."""
    t = TARGETS[mistake_id]
    return (t, LECTURE) if isinstance(t, str) else t


TARGET_SCENES = sorted({target(m) for m in TARGETS}, key=lambda t: (t[0], t[1].describe()))

#: Scenes on which "applies is False" is checked to mean "renders the reference" (every effect occurs).
SWEEP_SCENES = ["ambient-spheres", "diffuse-spheres", "ambient-diffuse-spheres", "flat-spheres", "specular-spheres",
                "ads-pawns", "per-pixel-pawns", "coarse-sphere", "normal-matrix", "scaled-spheres-gouraud",
                "backlit-spheres", "point-light-pawns", "spot-light-pawns", "attenuation", "multiple-lights"]

THRESHOLD = DEFAULT_THRESHOLD
_FRAMES: dict = {}  # frames of the reference and its variants, shared by the tests (renders are deterministic)
_SCENES: dict = {}


def scene_named(name: str):
    if name not in _SCENES:
        _SCENES[name] = resolve_scene(name)
    return _SCENES[name]


def model_of(scene, conventions: Conventions = LECTURE) -> LightingModel:
    return scene.default_model.model_copy(update={"conventions": conventions})


def frames(renderer, scene_name: str, mistake_id: str | None, conventions: Conventions = LECTURE
           ) -> tuple[Frame, Frame]:
    """(reference, variant) of a scene under its own model (with `conventions`), at its own size."""
    scene = scene_named(scene_name)
    size = (scene.image.width, scene.image.height)
    model = model_of(scene, conventions)
    ref = variant_frame(renderer, scene, model, None, size, _FRAMES)
    if mistake_id is None:
        return ref, ref
    return ref, variant_frame(renderer, scene, model, get_mistake(mistake_id), size, _FRAMES)


def score_loss(ref: Frame, other: Frame) -> float:
    m = compare(ref.rgb, ref.coverage, other.rgb, other.coverage, threshold=THRESHOLD, with_flip=False).metrics
    return 100.0 - score_scene(m)


# --- the registry ----------------------------------------------------------------------------------------------

def test_every_mistake_has_a_target_scene_where_it_applies():
    assert set(TARGETS) == set(MISTAKES_BY_ID)
    for mistake_id in TARGETS:
        scene_name, conventions = target(mistake_id)
        scene = scene_named(scene_name)
        assert get_mistake(mistake_id).applies(scene, model_of(scene, conventions)), (mistake_id, scene_name)


def test_registry_entries_are_complete():
    assert len(MISTAKES_BY_ID) == len(MISTAKES)
    for m in MISTAKES:
        assert re.fullmatch(r"[a-z0-9]+(-[a-z0-9]+)*", m.id), m.id
        assert m.title and m.title[0].isupper()
        # one sentence addressed to the student: starts with a capital, ends with the only full stop that
        # ends a sentence (dots inside code such as light.position.xyz are not followed by a space)
        for hint in (m.hint, *(h for _, _, h in m.convention_hints)):
            assert hint[0].isupper() and hint.endswith(".") and "\n" not in hint, m.id
            assert not re.search(r"[.!?]\s", hint), m.id
        for name, value, _ in m.convention_hints:
            Conventions(**{name: value})  # names a real convention and one of its values
        assert bool(m.defines) != bool(m.shading or m.specular), f"{m.id}: a define or a model swap"
        assert all(d.startswith("MISTAKE_") for d in m.defines)
    with pytest.raises(KeyError, match="unknown mistake"):
        get_mistake("no-such-mistake")


def test_every_hook_is_documented_and_used():
    sources = {p.name: p.read_text() for p in REFERENCE_DIR.glob("*") if p.suffix in (".glsl", ".vert", ".frag")}
    header = sources["lighting.glsl"].split("struct Light")[0]
    documented = set(re.findall(r"\bMISTAKE_[A-Z_]+", header))
    used_in_code = {d for text in sources.values()
                    for line in text.splitlines() if line.lstrip().startswith("#")
                    for d in re.findall(r"\bMISTAKE_[A-Z_]+", line)}
    defined = {d for m in MISTAKES for d in m.defines}
    assert defined == documented == used_in_code


def test_the_reference_itself_uses_no_hook():
    for name in SWEEP_SCENES:
        scene = scene_named(name)
        assert not any(k.startswith("MISTAKE_") for k, _ in reference_defines(scene, scene.default_model))


def test_model_swaps_change_the_model():
    phong = LightingModel.parse("phong/blinn-phong")
    assert get_mistake("gouraud-instead-of-phong").variant_model(phong) == LightingModel.parse("gouraud/blinn-phong")
    assert get_mistake("phong-instead-of-blinn-phong").variant_model(phong) == LightingModel.parse("phong/phong")
    assert get_mistake("blinn-phong-instead-of-phong").variant_model(LightingModel.parse("gouraud/phong")) == \
        LightingModel.parse("gouraud/blinn-phong")
    assert get_mistake("flat-instead-of-gouraud").variant_model(LightingModel.parse("gouraud")).shading == Shading.FLAT
    assert get_mistake("no-attenuation").variant_model(phong) == phong


# --- applies() ---------------------------------------------------------------------------------------------------

def _applies(mistake_id: str, scene_name: str, model: str | None = None) -> bool:
    scene = scene_named(scene_name)
    return get_mistake(mistake_id).applies(scene, LightingModel.parse(model) if model else scene.default_model)


def test_applies_follows_the_scene_and_the_model():
    # spot mistakes need a spot light
    for m in ("spot-angle-vs-cosine", "spot-inverted", "spot-on-ambient"):
        assert _applies(m, "spot-light-pawns") and not _applies(m, "per-pixel-pawns")
        assert not _applies(m, "point-light-pawns")
    # fragment renormalisation needs per-fragment shading
    assert _applies("no-fragment-renormalize", "coarse-sphere")
    assert not _applies("no-fragment-renormalize", "coarse-sphere", "gouraud/blinn-phong")
    assert not _applies("no-fragment-renormalize", "ads-pawns")
    # Phong <-> Blinn-Phong needs a specular term and the other model asked
    assert _applies("phong-instead-of-blinn-phong", "per-pixel-pawns")
    assert not _applies("phong-instead-of-blinn-phong", "per-pixel-pawns", "phong/phong")
    assert _applies("blinn-phong-instead-of-phong", "per-pixel-pawns", "phong/phong")
    for m in ("phong-instead-of-blinn-phong", "half-vector-not-normalized", "eye-vector-reversed",
              "specular-not-gated", "shininess-ignored"):
        assert not _applies(m, "diffuse-spheres"), m
    assert _applies("reflect-wrong-sign", "specular-spheres") and not _applies("reflect-wrong-sign", "per-pixel-pawns")
    assert _applies("half-vector-not-normalized", "per-pixel-pawns")
    assert not _applies("half-vector-not-normalized", "specular-spheres")
    # shading swaps need the finer shading asked
    assert _applies("gouraud-instead-of-phong", "per-pixel-pawns")
    assert not _applies("gouraud-instead-of-phong", "ads-pawns")
    assert _applies("flat-instead-of-gouraud", "ads-pawns")
    assert not _applies("flat-instead-of-gouraud", "flat-spheres")
    # ambient only: nothing varies over a surface, flat = Gouraud = Phong, no light direction at all
    for m in ("flat-instead-of-gouraud", "light-direction-reversed", "directional-as-point", "no-clamp-diffuse",
              "light-in-eye-space"):
        assert not _applies(m, "ambient-spheres"), m
    # several lights
    assert _applies("first-light-only", "multiple-lights")
    assert not _applies("first-light-only", "per-pixel-pawns")
    # a nonzero global ambient
    assert _applies("global-ambient-missing", "ambient-spheres") and _applies("global-ambient-missing", "multiple-lights")
    assert not _applies("global-ambient-missing", "ambient-diffuse-spheres")
    # attenuation
    assert _applies("no-attenuation", "attenuation") and not _applies("no-attenuation", "per-pixel-pawns")
    # the normal matrix: only non-uniform scale tells it from the model matrix; uniform scale changes lengths
    assert _applies("model-matrix-normals", "normal-matrix")
    assert not _applies("model-matrix-normals", "scaled-spheres-gouraud")
    assert not _applies("model-matrix-normals", "per-pixel-pawns")
    assert _applies("no-vertex-renormalize", "scaled-spheres-gouraud")
    assert not _applies("no-vertex-renormalize", "scaled-spheres-gouraud", "phong/blinn-phong")
    assert _applies("no-vertex-renormalize", "normal-matrix")
    assert not _applies("no-vertex-renormalize", "diffuse-spheres")
    # directional lights only for directional-as-point; the view only moves lights that are not at its fixed points
    assert _applies("directional-as-point", "diffuse-spheres")
    assert not _applies("directional-as-point", "point-light-pawns")


def test_applies_on_hand_made_scenes():
    sun = {"type": "directional", "to_light": [0.3, 0.5, 1.0]}
    shiny = {"diffuse": [0.5, 0.5, 0.5], "specular": [1, 1, 1], "shininess": 16.0}
    faceted = parse_scene({"name": "cube", "lights": [sun],
                           "objects": [{"mesh": {"kind": "cube"}, "material": shiny}]})
    # faceted normals are the same at a triangle's corners: interpolation keeps them unit length
    assert not get_mistake("no-fragment-renormalize").applies(faceted)
    # camera at the origin looking down -z: the view matrix is the identity
    at_origin = parse_scene({"name": "o", "camera": {"eye": [0, 0, 0], "target": [0, 0, -1]}, "lights": [sun],
                             "objects": [{"mesh": {"kind": "sphere"}, "transform": {"translate": [0, 0, -4]},
                                          "material": shiny}]})
    assert not get_mistake("light-in-eye-space").applies(at_origin)
    assert not get_mistake("eye-at-origin").applies(at_origin)
    assert get_mistake("eye-vector-reversed").applies(at_origin)
    # shininess 1 already: ignoring it changes nothing
    dull = parse_scene({"name": "d", "lights": [sun],
                        "objects": [{"mesh": {"kind": "sphere"}, "material": {**shiny, "shininess": 1.0}}]})
    assert not get_mistake("shininess-ignored").applies(dull)
    # a sheared model matrix is not a scaled rotation either
    rotated_scaled = parse_scene({"name": "r", "lights": [sun], "objects": [
        {"mesh": {"kind": "sphere"}, "transform": {"rotate_deg": [30, 40, 50], "scale": 2.5}, "material": shiny}]})
    assert not get_mistake("model-matrix-normals").applies(rotated_scaled)
    assert get_mistake("no-vertex-renormalize").applies(rotated_scaled, LightingModel.parse("gouraud"))
    assert not get_mistake("no-vertex-renormalize").applies(rotated_scaled, LightingModel.parse("phong"))


def test_applicable_mistakes_keeps_registry_order():
    scene = scene_named("multiple-lights")
    found = applicable_mistakes(scene)
    assert [m.id for m in found] == [m.id for m in MISTAKES if m in found]
    assert {"first-light-only", "global-ambient-missing", "spot-inverted", "no-attenuation"} <= {m.id for m in found}


@pytest.mark.parametrize("scene_name", SWEEP_SCENES)
def test_a_mistake_that_does_not_apply_renders_the_reference(gl, renderer, scene_name):
    """applies() is False only where the mistake cannot change the image (up to float rounding)."""
    scene = scene_named(scene_name)
    model = scene.default_model
    size = (48, 32)
    ref = renderer.render_reference(scene, model, size=size)
    for m in MISTAKES:
        if m.applies(scene, model):
            continue
        if (m.when_shading and m.when_shading != model.shading) or (m.when_specular and m.when_specular != model.specular):
            continue  # a swap from a model that is not asked: not this mistake
        variant = render_mistake(renderer, scene, model, m, size=size)
        assert np.array_equal(variant.coverage, ref.coverage), m.id
        assert np.abs(variant.colour - ref.colour).max() < 1e-4, m.id


#: Each convention with scenes where it shows, for the sweep below (every effect it touches occurs).
CONVENTION_SWEEP = [
    (Conventions(specular_gating="none"), ["backlit-spheres", "specular-spheres", "per-pixel-pawns"]),
    (Conventions(spot_edge="smooth"), ["spot-smooth-pawns", "spot-smooth-side", "spot-light-pawns"]),
    (Conventions(renormalize="fragment"), ["normal-matrix", "scaled-spheres-gouraud", "coarse-sphere"]),
    (Conventions(two_sided=True), ["two-sided-planes", "per-pixel-pawns"]),
]


@pytest.mark.parametrize("conventions, scene_name", [(c, n) for c, names in CONVENTION_SWEEP for n in names],
                         ids=[f"{c.describe()}-{n}" for c, names in CONVENTION_SWEEP for n in names])
def test_under_a_convention_a_mistake_that_does_not_apply_renders_its_reference(gl, renderer, conventions,
                                                                                 scene_name):
    """The convention's own mistakes and those it makes impossible: applies() is False only where the hook
    changes nothing under that convention (specular-not-gated where nothing is gated, ...), under every
    shading the scene allows."""
    scene = scene_named(scene_name)
    size = (48, 32)
    for shading in Shading:
        model = scene.default_model.model_copy(update={"shading": shading, "conventions": conventions})
        ref = renderer.render_reference(scene, model, size=size)
        for m in MISTAKES:
            if m.applies(scene, model) or not m.defines:
                continue
            if m.when_shading and m.when_shading != model.shading or \
                    m.when_specular and m.when_specular != model.specular:
                continue
            variant = render_mistake(renderer, scene, model, m, size=size)
            assert np.array_equal(variant.coverage, ref.coverage), m.id
            assert np.abs(variant.colour - ref.colour).max() < 1e-4, (m.id, str(model))


def test_mistakes_that_are_a_convention_do_not_exist_under_it():
    backlit, fine = scene_named("backlit-spheres"), scene_named("normal-matrix")
    ungated = model_of(backlit, Conventions(specular_gating="none"))
    assert get_mistake("specular-not-gated").applies(backlit) and not get_mistake("specular-not-gated").applies(
        backlit, ungated)
    assert get_mistake("specular-gated").applies(backlit, ungated) and not get_mistake("specular-gated").applies(
        backlit)
    fragment = model_of(fine, Conventions(renormalize="fragment"))
    assert get_mistake("no-vertex-renormalize").applies(fine)
    assert not get_mistake("no-vertex-renormalize").applies(fine, fragment)
    gouraud = fragment.model_copy(update={"shading": Shading.GOURAUD})
    assert get_mistake("no-vertex-renormalize").applies(fine, gouraud)  # per vertex it is lit unnormalised
    assert get_mistake("vertex-renormalized").applies(fine, fragment)
    assert not get_mistake("vertex-renormalized").applies(fine) and not get_mistake("vertex-renormalized").applies(
        fine, gouraud)
    smooth_pawns = scene_named("spot-smooth-pawns")
    smooth = model_of(smooth_pawns, Conventions(spot_edge="smooth"))
    for cutoff_mistake in ("spot-angle-vs-cosine", "spot-inverted"):
        assert get_mistake(cutoff_mistake).applies(smooth_pawns) and not get_mistake(cutoff_mistake).applies(
            smooth_pawns, smooth)
    assert get_mistake("spot-hard-edge").applies(smooth_pawns, smooth)
    assert not get_mistake("spot-hard-edge").applies(smooth_pawns)
    # a spot light without an inner cone keeps its hard edge under the smooth convention
    assert not get_mistake("spot-hard-edge").applies(scene_named("spot-light-pawns"), smooth)
    planes, pawns = scene_named("two-sided-planes"), scene_named("per-pixel-pawns")
    two_sided = Conventions(two_sided=True)
    assert get_mistake("one-sided-lighting").applies(planes, model_of(planes, two_sided))
    assert not get_mistake("one-sided-lighting").applies(planes)
    assert not get_mistake("one-sided-lighting").applies(pawns, model_of(pawns, two_sided))  # closed meshes


def test_hints_speak_in_the_assignments_convention():
    m = get_mistake("no-fragment-renormalize")
    scene = scene_named("coarse-sphere")
    assert "again" in m.hint_for(scene, scene.default_model)
    fragment_only = m.hint_for(scene, model_of(scene, Conventions(renormalize="fragment")))
    assert "again" not in fragment_only and "there only" in fragment_only
    assert get_mistake("spot-hard-edge").hint_for() == get_mistake("spot-hard-edge").hint


# --- the variants --------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("mistake_id", list(TARGETS))
def test_variant_loses_at_least_10_points_on_its_target_scene(gl, renderer, mistake_id):
    scene_name, conventions = target(mistake_id)
    ref, variant = frames(renderer, scene_name, mistake_id, conventions)
    assert np.isfinite(variant.colour).all()
    assert np.array_equal(variant.coverage, ref.coverage)  # lighting mistakes never move silhouettes
    assert score_loss(ref, variant) >= 10.0


def test_render_reference_without_extra_defines_is_unchanged(gl, renderer):
    scene = scene_named("per-pixel-pawns")
    a = renderer.render_reference(scene, size=(64, 48))
    b = renderer.render_reference(scene, size=(64, 48), extra_defines=())
    assert np.array_equal(a.colour, b.colour)
    assert renderer.programs.reference(scene, scene.default_model) is renderer.programs.get(
        REFERENCE_DIR / "reference.vert", REFERENCE_DIR / "reference.frag", reference_defines(scene, scene.default_model))


def test_light_in_eye_space_binds_the_view_matrix(gl, renderer):
    """The variant's extra uniform u_view is bound: with the camera at the origin looking down -z the view
    is the identity and the variant renders the reference (an unbound u_view, zero, would not)."""
    lamp = {"type": "point", "position": [1.0, 1.0, -2.0], "attenuation": [1.0, 0.1, 0.0]}
    scene = parse_scene({"name": "o", "camera": {"eye": [0, 0, 0], "target": [0, 0, -1]}, "lights": [lamp],
                         "objects": [{"mesh": {"kind": "sphere"}, "transform": {"translate": [0, 0, -4]}}]})
    m = get_mistake("light-in-eye-space")
    assert not m.applies(scene)
    ref = renderer.render_reference(scene, size=(48, 48))
    assert np.abs(render_mistake(renderer, scene, None, m, size=(48, 48)).colour - ref.colour).max() < 1e-5
    moved = scene.model_copy(update={"camera": scene.camera.model_copy(update={"eye": (0.0, 0.0, 0.5)})})
    assert m.applies(moved)


# --- diagnosis -------------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("mistake_id", list(TARGETS))
def test_diagnosis_names_the_mistake_of_its_variant(gl, renderer, mistake_id):
    scene_name, conventions = target(mistake_id)
    scene = scene_named(scene_name)
    ref, variant = frames(renderer, scene_name, mistake_id, conventions)
    d = diagnose(renderer, scene, model_of(scene, conventions), variant, threshold=THRESHOLD, reference_frame=ref,
                 cache=_FRAMES)
    assert isinstance(d, Diagnosis) and d.mistake_id == mistake_id
    assert d.hint == get_mistake(mistake_id).hint_for(scene, model_of(scene, conventions))
    assert d.title == get_mistake(mistake_id).title
    assert d.error_vs_variant <= 0.5 * d.error_vs_reference
    assert d.fraction_over_threshold_vs_variant <= min(0.05, 0.5 * d.fraction_over_threshold_vs_reference)


@pytest.mark.parametrize("mistake_id", list(TARGETS))
def test_diagnosis_survives_small_differences(gl, renderer, mistake_id):
    """A student's version of the mistake is not bit-identical to the variant: +-1.5/255 of noise."""
    scene_name, conventions = target(mistake_id)
    scene = scene_named(scene_name)
    ref, variant = frames(renderer, scene_name, mistake_id, conventions)
    rng = np.random.default_rng(sum(map(ord, mistake_id)))
    noise = rng.uniform(-1.5 / 255, 1.5 / 255, variant.colour.shape).astype(np.float32)
    noise[..., 3] = 0
    student = Frame(variant.colour + noise * variant.coverage[..., None], variant.coverage)
    d = diagnose(renderer, scene, model_of(scene, conventions), student, threshold=THRESHOLD, reference_frame=ref,
                 cache=_FRAMES)
    assert d is not None and d.mistake_id == mistake_id


def _diagnose_by_the_rule(renderer, scene, student: Frame, reference: Frame):
    """grader.grading.diagnosis's rule, computed the slow way (every variant compared in full with compare())."""
    from grader.grading.diagnosis import ALTERNATIVE_SLACK, ERROR_RATIO, MAX_VARIANT_FRACTION, PASS_FRACTION

    def screen(frame):
        return np.nan_to_num(frame.rgb, nan=0.0, posinf=1.0, neginf=0.0)

    def fit(frame):
        m = compare(screen(frame), frame.coverage, screen(student), student.coverage, threshold=THRESHOLD,
                    with_flip=False).metrics
        return m.tolerant_mean_error, m.fraction_over_threshold

    e_ref, f_ref = fit(reference)
    if f_ref <= PASS_FRACTION:
        return None
    size = (student.colour.shape[1], student.colour.shape[0])
    explaining = []
    for mistake in MISTAKES:
        if mistake.applies(scene, scene.default_model):
            e, f = fit(variant_frame(renderer, scene, scene.default_model, mistake, size, _FRAMES))
            if e <= ERROR_RATIO * e_ref and f <= ERROR_RATIO * f_ref and f <= MAX_VARIANT_FRACTION:
                explaining.append((mistake.id, e, f))
    if not explaining:
        return None
    best = min(explaining, key=lambda item: item[1])
    return (best[0], e_ref, best[1], f_ref, best[2],
            tuple(i for i, e, _ in explaining if i != best[0] and e <= ALTERNATIVE_SLACK * best[1] + 1e-9))


@pytest.mark.parametrize("scene_name, mistake_id", [
    ("specular-spheres", "reflect-wrong-sign"), ("spot-light-pawns", "spot-inverted"),
    ("multiple-lights", "first-light-only"), ("per-pixel-pawns", "specular-diffuse-colour"),
    ("coarse-sphere", "no-fragment-renormalize"), ("attenuation", "no-attenuation"),
    ("specular-spheres", None)])
def test_diagnosis_shortcuts_give_the_rule_exactly(gl, renderer, scene_name, mistake_id):
    """Comparing only where a variant differs, and skipping variants a bound rules out, changes nothing."""
    scene = scene_named(scene_name)
    ref, variant = frames(renderer, scene_name, mistake_id)
    rng = np.random.default_rng(3)
    students = [variant]
    for amplitude in (1.5 / 255, 6 / 255):  # a student's version of it, and a sloppier one
        noise = rng.uniform(-amplitude, amplitude, variant.colour.shape).astype(np.float32)
        noise[..., 3] = 0
        students.append(Frame(variant.colour + noise * variant.coverage[..., None], variant.coverage))
    partly = variant.colour.copy()
    partly[: partly.shape[0] // 2] = ref.colour[: partly.shape[0] // 2]  # the mistake in half the image
    students.append(Frame(partly, variant.coverage))
    for student in students:
        d = diagnose(renderer, scene, None, student, threshold=THRESHOLD, reference_frame=ref, cache=_FRAMES)
        want = _diagnose_by_the_rule(renderer, scene, student, ref)
        got = None if d is None else (d.mistake_id, d.error_vs_reference, d.error_vs_variant,
                                      d.fraction_over_threshold_vs_reference, d.fraction_over_threshold_vs_variant,
                                      d.alternatives)
        assert got == want


def test_a_stored_difference_is_the_one_against_the_reference_asked_about(gl, renderer):
    """block_against keeps a variant's difference (window, coverage, the floor: block_floor needs no student; and
    its Block, read only when asked for) per variant and reference: asked against another reference frame, it is
    that frame's, not the first one's; read back from the store, the same arrays; with its block lost from the
    store, the block is made again from the frame."""
    from grader.grading.diagnosis import block_against
    from grader.grading.mistakes import variant_key
    from grader.imaging.compare import Block, block_floor, difference_box

    scene = scene_named("specular-spheres")
    ref, variant = frames(renderer, "specular-spheres", "reflect-wrong-sign")
    other = ref.colour.copy()
    other[..., :3] *= 0.8
    other_ref = Frame(other, ref.coverage)
    key = variant_key(scene, scene.default_model, get_mistake("reflect-wrong-sign"), (ref.colour.shape[1],
                                                                                   ref.colour.shape[0]),
                      renderer.settings)
    store: dict = {}
    renders = []

    def frame() -> Frame:
        renders.append(1)
        return variant

    for k, reference in enumerate((ref, other_ref, ref)):
        box = difference_box(variant.prepared(), reference.prepared())
        want = Block.of(variant.prepared(), box)
        got = block_against(key, frame, reference, store)
        assert got is not None and got.window == box
        floor = block_floor(want, reference.prepared())
        if k < 2:  # made here: the floor itself
            np.testing.assert_array_equal(got.floor, floor)
        else:  # read back: at least 0, in float16 rounded down (still a lower bound), within its rounding
            floor = np.maximum(floor, 0.0)
            assert np.all(got.floor <= floor) and np.max(floor - got.floor) <= 1e-3 and got.floor.min() >= 0.0
        np.testing.assert_array_equal(got.coverage, want.coverage)
        for name, array in want.arrays().items():
            np.testing.assert_array_equal(got.block.arrays()[name], array)
    assert len(renders) == 2  # once per reference: the third call read the store
    for k in [k for k in store if k[-1] == "block"]:
        del store[k]
    again = block_against(key, frame, ref, store)
    assert again is not None and len(renders) == 2  # the head is enough until the block is asked for
    np.testing.assert_array_equal(again.block.padded, Block.of(variant.prepared(), again.window).padded)
    assert len(renders) == 3 and any(k[-1] == "block" for k in store)
    assert block_against(key, lambda: ref, ref, {}) is None  # no difference at all


def test_a_workers_differences_are_made_once_and_read_from_the_store_by_a_new_one(gl, renderer, tmp_path):
    """Through a worker's ArraysMap, block_against unpacks a head and reads a block once per process (its
    `made`): asked again, the same Difference, the store not read; after clear() (the pipeline's bound) and in a
    new map over the same folder (a fresh process), read from the store again, with the same window, coverage
    and floor."""
    from grader.engine.framestore import FrameStore
    from grader.grading.diagnosis import block_against
    from grader.grading.mistakes import variant_key
    from grader.grading.references import ArraysMap

    scene = scene_named("specular-spheres")
    ref, variant = frames(renderer, "specular-spheres", "reflect-wrong-sign")
    key = variant_key(scene, scene.default_model, get_mistake("reflect-wrong-sign"),
                      (ref.colour.shape[1], ref.colour.shape[0]), renderer.settings)
    renders = []

    def frame() -> Frame:
        renders.append(1)
        return variant

    made = block_against(key, frame, ref, ArraysMap(FrameStore(tmp_path, environment=("env",)), "d"))
    assert made is not None and renders == [1]
    store = FrameStore(tmp_path, environment=("env",))
    differences = ArraysMap(store, "d")
    first = block_against(key, frame, ref, differences)
    assert first is not None and renders == [1]
    _ = first.block
    reads = store.stats.hits
    assert block_against(key, frame, ref, differences) is first and store.stats.hits == reads
    differences.clear()
    again = block_against(key, frame, ref, differences)
    assert again is not None and again is not first and store.stats.hits > reads and renders == [1]
    for got in (first, again):
        assert got.window == made.window
        np.testing.assert_array_equal(got.coverage, made.coverage)
        assert np.all(got.floor <= np.maximum(made.floor, 0.0)) and not got.floor.flags.writeable
        np.testing.assert_array_equal(got.block.padded, made.block.padded)


def test_the_likely_mistakes_tried_first_change_nothing_but_the_work(gl, renderer, monkeypatch):
    """diagnose(likely=...) tries those mistakes first (the pipeline passes the other scenes' diagnoses): the
    same diagnosis whatever is named, ties included (reflect-wrong-sign and eye-vector-reversed render the same
    image: the registry's first is named), and fewer variants compared in full once the best is known."""
    import grader.grading.diagnosis as diagnosis_module

    compared: list[int] = []
    block_fit = diagnosis_module.block_fit

    def counted(*args, **kwargs):
        compared.append(1)
        return block_fit(*args, **kwargs)

    monkeypatch.setattr(diagnosis_module, "block_fit", counted)

    def student_of(variant: Frame) -> Frame:
        noise = np.random.default_rng(11).uniform(-1.5 / 255, 1.5 / 255, variant.colour.shape).astype(np.float32)
        noise[..., 3] = 0
        return Frame(variant.colour + noise * variant.coverage[..., None], variant.coverage)

    def diagnosed(scene_name: str, mistake_id: str, likely: tuple[str, ...]):
        ref, variant = frames(renderer, scene_name, mistake_id)
        compared.clear()
        found = diagnose(renderer, scene_named(scene_name), None, student_of(variant), threshold=THRESHOLD,
                         reference_frame=ref, cache=_FRAMES, likely=likely)
        return found, len(compared)

    plain, _ = diagnosed("specular-spheres", "reflect-wrong-sign", ())
    assert plain.mistake_id == "reflect-wrong-sign" and "eye-vector-reversed" in plain.alternatives
    for likely in (("eye-vector-reversed",), ("eye-vector-reversed", "reflect-wrong-sign"), ("no-attenuation",)):
        assert diagnosed("specular-spheres", "reflect-wrong-sign", likely)[0] == plain, likely
    plain, work = diagnosed("normal-matrix", "eye-at-origin", ())
    assert plain.mistake_id == "eye-at-origin"
    found, fewer = diagnosed("normal-matrix", "eye-at-origin", ("eye-at-origin",))
    assert found == plain and fewer < work


def test_identical_variants_are_reported_as_alternatives(gl, renderer):
    """In Phong specular reflect(L, N) and V reversed both give -R.V: the first is named, the other listed."""
    ref, variant = frames(renderer, "specular-spheres", "reflect-wrong-sign")
    d = diagnose(renderer, scene_named("specular-spheres"), None, variant, threshold=THRESHOLD,
                 reference_frame=ref, cache=_FRAMES)
    assert d.mistake_id == "reflect-wrong-sign" and "eye-vector-reversed" in d.alternatives
    assert d.to_dict()["alternatives"] == list(d.alternatives)


@pytest.mark.parametrize("scene_name, conventions", TARGET_SCENES,
                         ids=[f"{n} {c.describe()}".strip() for n, c in TARGET_SCENES])
def test_no_diagnosis_for_the_reference(gl, renderer, scene_name, conventions):
    scene = scene_named(scene_name)
    model = model_of(scene, conventions)
    ref, _ = frames(renderer, scene_name, None, conventions)
    assert diagnose(renderer, scene, model, ref, threshold=THRESHOLD, cache=_FRAMES) is None
    noisy = Frame(ref.colour + np.float32(1.0 / 255) * ref.coverage[..., None], ref.coverage)
    assert diagnose(renderer, scene, model, noisy, threshold=THRESHOLD, reference_frame=ref, cache=_FRAMES) is None


def test_no_diagnosis_for_an_image_no_mistake_explains(gl, renderer):
    scene = scene_named("per-pixel-pawns")
    ref, _ = frames(renderer, "per-pixel-pawns", None)
    rng = np.random.default_rng(7)
    garbage = Frame(rng.uniform(0, 1, ref.colour.shape).astype(np.float32), ref.coverage)
    assert diagnose(renderer, scene, None, garbage, threshold=THRESHOLD, reference_frame=ref, cache=_FRAMES) is None


def test_nan_shows_black_for_the_diagnosis(gl, renderer):
    """An unclamped pow() of a negative cosine is NaN; on screen it is black, as the variant renders it."""
    scene = scene_named("specular-spheres")
    ref, variant = frames(renderer, "specular-spheres", "no-clamp-specular")
    black = variant.coverage & (variant.rgb.max(axis=-1) == 0) & (ref.rgb.max(axis=-1) > 0.05)
    assert black.sum() > 100
    colour = variant.colour.copy()
    colour[black, :3] = np.nan
    d = diagnose(renderer, scene, None, Frame(colour, variant.coverage), threshold=THRESHOLD,
                 reference_frame=ref, cache=_FRAMES)
    assert d is not None and d.mistake_id == "no-clamp-specular"


def test_variant_frames_are_cached_per_scene_model_mistake_and_size(gl, renderer):
    scene = scene_named("coarse-sphere")
    ref, variant = frames(renderer, "coarse-sphere", "no-fragment-renormalize")
    cache: dict = {}
    first = diagnose(renderer, scene, None, variant, threshold=THRESHOLD, cache=cache)
    size = (scene.image.width, scene.image.height)
    assert variant_key(scene, scene.default_model, None, size) in cache
    assert variant_key(scene, scene.default_model, get_mistake("no-fragment-renormalize"), size) in cache
    assert len(cache) == 1 + len(applicable_mistakes(scene))

    class Frozen(dict):
        def __setitem__(self, key, value):
            raise AssertionError(f"rendered again: {key}")

    again = diagnose(renderer, scene, None, variant, threshold=THRESHOLD, cache=Frozen(cache))
    assert again == first
    # another size is another key
    small = render_mistake(renderer, scene, None, get_mistake("no-fragment-renormalize"), size=(50, 50))
    diagnose(renderer, scene, None, small, threshold=THRESHOLD, cache=cache)
    assert variant_key(scene, scene.default_model, None, (50, 50)) in cache


# --- which lighting model the image matches ---------------------------------------------------------------------------

def test_match_model_picks_gouraud_for_a_gouraud_image(gl, renderer):
    for name in ("coarse-sphere", "per-pixel-pawns", "diffuse-spheres"):
        scene = scene_named(name)
        gouraud = LightingModel(shading=Shading.GOURAUD, specular=scene.default_model.specular)
        image = renderer.render_reference(scene, gouraud)
        best, errors = match_model(renderer, scene, image, cache=_FRAMES)
        assert LightingModel.parse(best).shading == Shading.GOURAUD, (name, errors)
        assert best == str(gouraud) and errors[best] == 0.0


def test_match_model_picks_phong_phong_for_a_phong_specular_image(gl, renderer):
    scene = scene_named("per-pixel-pawns")
    image = renderer.render_reference(scene, LightingModel.parse("phong/phong"))
    models = ["flat/phong", "flat/blinn-phong", "gouraud/phong", "gouraud/blinn-phong", "phong/phong",
              "phong/blinn-phong"]
    best, errors = match_model(renderer, scene, image, models, cache=_FRAMES)
    assert best == "phong/phong"
    assert set(errors) == set(models) and min(errors.values()) == errors["phong/phong"]
    assert sorted(errors.values())[1] > 0.005  # the runner-up is clearly worse


def test_match_model_of_a_mistake_is_its_swapped_model(gl, renderer):
    ref, variant = frames(renderer, "specular-spheres", "blinn-phong-instead-of-phong")
    best, _ = match_model(renderer, scene_named("specular-spheres"), variant, cache=_FRAMES)
    assert best == "gouraud/blinn-phong"
    with pytest.raises(ValueError):
        match_model(renderer, scene_named("specular-spheres"), variant, [])


def test_specular_models_are_swapped_only_with_specular():
    assert get_mistake("phong-instead-of-blinn-phong").specular == SpecularModel.PHONG
    assert not get_mistake("phong-instead-of-blinn-phong").applies(scene_named("ambient-diffuse-spheres"))


def test_every_mistake_allows_the_model_its_variant_is_rendered_with():
    from grader.grading.mistakes import MISTAKES
    from grader.spec.scene import LightingModel, Shading, SpecularModel

    for mistake in MISTAKES:
        for shading in Shading:
            for specular in SpecularModel:
                model = LightingModel(shading=shading, specular=specular)
                if mistake.when_shading not in (None, shading) or mistake.when_specular not in (None, specular):
                    continue  # the mistake does not exist under this model
                variant = mistake.variant_model(model)
                assert variant.shading in mistake.possible_shading, (mistake.id, str(model))
                assert variant.specular in mistake.possible_specular, (mistake.id, str(model))
    from grader.grading.mistakes import get_mistake
    assert get_mistake("no-fragment-renormalize").possible_shading == {Shading.PHONG}
    assert get_mistake("half-vector-not-normalized").possible_specular == {SpecularModel.BLINN_PHONG}
