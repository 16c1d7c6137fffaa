"""The library of known student mistakes, each a variant of the reference lighting.

A :class:`Mistake` turns the reference into the image a student's shader with exactly that mistake would
render: either by a ``MISTAKE_<ID>`` define that switches on a small hook in ``reference_shaders/``
(listed in the header of ``lighting.glsl``) or by a lighting-model swap (Phong <-> Blinn-Phong specular,
Gouraud instead of Phong shading, flat instead of Gouraud). Variant renders are reference code: trusted,
deterministic and cacheable per (scene, model, mistake, size, render settings) -- see :func:`variant_key`.

``Mistake.applies(scene, model)`` is True only when the mistake *can* change that scene's image under that
lighting model (a spot mistake needs a spot light, a renormalisation mistake needs per-fragment shading, ...).
It is a necessary condition, decided from the scene data alone; whether the change is large enough to be
seen is measured by the diagnosis (grader/diagnosis.py).

The model carries the assignment's lighting conventions (grader/spec/conventions.py): a mistake that is the
convention itself does not exist under it (`specular-not-gated` where the specular is not gated,
`no-vertex-renormalize` where normals are normalised per fragment only; its hook then changes nothing), and
some exist only under one (`specular-gated`, `spot-hard-edge`, `vertex-renormalized`, `one-sided-lighting`).
`hint_for(model)` says it in the convention's words.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from grader.engine.geometry import object_geometry
from grader.engine.render import Frame, Renderer, set_uniform
from grader.engine.shaders import REFERENCE_DIR, Defines, reference_defines, reference_version
from grader.spec.scene import Effect, LightingModel, Scene, Shading, SpecularModel, active_light_count

Condition = Callable[[Scene, LightingModel], bool]


@dataclass(frozen=True)
class Mistake:
    """One known mistake: how to render it and what to tell the student.

    `defines` are added to the reference's defines; `shading` / `specular`, when set, replace the lighting
    model's shading frequency / specular model (a model swap). `when_shading` / `when_specular` name what
    the assignment must ask for the mistake to exist (Gouraud *instead of Phong* needs Phong shading asked);
    `condition` is what the scene must contain for it to show. `hint` is one sentence that tells the student
    what to look at in their code. `gouraud_defines` are added when the variant is shaded per vertex with
    interpolation (Gouraud): what the student's code does there beyond the hook (an unclamped vertex colour).
    `possible_shading` / `possible_specular` are the models a shader making this mistake can have used (a
    renormalisation of the interpolated normal exists only per fragment): the model report
    (grader.grading.matching) never names a model a diagnosed mistake rules out.
    """

    id: str
    title: str
    hint: str
    defines: tuple[str, ...] = ()
    shading: Shading | None = None
    specular: SpecularModel | None = None
    when_shading: Shading | None = None
    when_specular: SpecularModel | None = None
    gouraud_defines: tuple[str, ...] = ()
    condition: Condition = field(default=lambda scene, model: True, compare=False, repr=False)
    possible_shading: frozenset[Shading] = frozenset(Shading)
    possible_specular: frozenset[SpecularModel] = frozenset(SpecularModel)
    convention_hints: tuple[tuple[str, object, str], ...] = ()  # (convention field, value, hint said instead)

    def hint_for(self, model: LightingModel | None) -> str:
        """The hint in the words of `model`'s conventions (the first matching `convention_hints` entry)."""
        if model is not None:
            for name, value, hint in self.convention_hints:
                if getattr(model.conventions, name) == value:
                    return hint
        return self.hint

    def variant_model(self, model: LightingModel) -> LightingModel:
        """The lighting model the variant is rendered with."""
        update: dict[str, Shading | SpecularModel] = {}
        if self.shading is not None:
            update["shading"] = self.shading
        if self.specular is not None:
            update["specular"] = self.specular
        return model.model_copy(update=update) if update else model

    @property
    def define_pairs(self) -> Defines:
        return tuple((d, "") for d in self.defines)

    def variant_define_pairs(self, model: LightingModel) -> Defines:
        """The defines added to the reference's for the variant of `model` (the hooks, and `gouraud_defines`
        when the variant shades per vertex with interpolation)."""
        extra = self.gouraud_defines if self.defines and self.variant_model(model).shading == Shading.GOURAUD else ()
        return tuple((d, "") for d in (*self.defines, *extra))

    def applies(self, scene: Scene, model: LightingModel | None = None) -> bool:
        """True when this mistake can change `scene`'s image under `model` (default: the scene's model)."""
        model = model or scene.default_model
        if self.when_shading is not None and model.shading != self.when_shading:
            return False
        if self.when_specular is not None and (model.specular != self.when_specular
                                               or Effect.SPECULAR not in scene.effects):
            return False
        if self.variant_model(model) == model and not self.defines:
            return False
        return bool(self.condition(scene, model))


# --- conditions: what a scene must contain for a mistake to show ---------------------------------------------

def _has(*effects: Effect) -> Condition:
    return lambda scene, model: all(e in scene.effects for e in effects)


def _all(*conditions: Condition) -> Condition:
    return lambda scene, model: all(c(scene, model) for c in conditions)


def _lit(scene: Scene, model: LightingModel) -> bool:
    """Some light direction reaches the image: a diffuse or specular term with at least one light."""
    return bool(scene.lights) and (Effect.DIFFUSE in scene.effects or Effect.SPECULAR in scene.effects)


def _active_lights(scene: Scene):
    return scene.lights[: active_light_count(scene)]


def _nonzero(colour) -> bool:
    return any(c > 0 for c in colour)


def _varies_over_surface(scene: Scene, model: LightingModel) -> bool:
    """Lighting that changes across a surface: diffuse or specular, or attenuated (ambient of) positional lights."""
    return _lit(scene, model) or Effect.ATTENUATION in scene.effects


def _not_conformal(m: np.ndarray) -> bool:
    """m is not a scaled rotation (m^T m is not a multiple of I): it changes directions non-uniformly."""
    g = m.T @ m
    return not np.allclose(g, np.identity(3) * np.trace(g) / 3.0, rtol=1e-6, atol=1e-9 * np.trace(g))


def _model_matrix_differs(scene: Scene, model: LightingModel) -> bool:
    """normalize(M n) and normalize(M^-T n) differ in direction only when M is not a scaled rotation."""
    return _lit(scene, model) and any(_not_conformal(object_geometry(o).model[:3, :3]) for o in scene.objects)


def _world_normal_lengths(geometry) -> np.ndarray:
    """|model_it n| per triangle corner, shape (triangles, 3)."""
    n = geometry.mesh.normals.astype(np.float64) @ geometry.model_it.T
    return np.linalg.norm(n, axis=1)[geometry.mesh.indices.reshape(-1, 3)]


def _vertex_lengths_matter(scene: Scene, model: LightingModel) -> bool:
    """Vertex normals not renormalised after the normal matrix: per-vertex lighting sees their length
    wherever it is not 1; per-fragment lighting (which renormalises) only sees lengths that differ between
    the corners of a triangle (they tilt the interpolated direction). Zero normals stay zero either way."""
    if not _lit(scene, model):
        return False
    for obj in scene.objects:
        lengths = _world_normal_lengths(object_geometry(obj))
        nonzero = lengths > 0
        if model.shading != Shading.PHONG:
            if np.any(nonzero & (np.abs(lengths - 1.0) > 1e-6)):
                return True
            continue
        hi = np.where(nonzero, lengths, -np.inf).max(axis=1)
        lo = np.where(nonzero, lengths, np.inf).min(axis=1)
        if np.any((nonzero.sum(axis=1) >= 2) & (hi - lo > 1e-6 * hi)):
            return True
    return False


def _normals_vary_in_a_triangle(scene: Scene, model: LightingModel) -> bool:
    """Interpolation shortens the normal only where a triangle's corner normals point different ways."""
    for obj in scene.objects:
        g = object_geometry(obj)
        n = g.mesh.normals.astype(np.float64) @ g.model_it.T
        length = np.linalg.norm(n, axis=1, keepdims=True)
        unit = np.divide(n, length, out=np.zeros_like(n), where=length > 0)[g.mesh.indices.reshape(-1, 3)]
        if np.abs(unit - unit[:, :1]).max(initial=0.0) > 1e-6:
            return True
    return False


def _view_moves_lights(scene: Scene, model: LightingModel) -> bool:
    """The view matrix changes some light's (position, w): its rotation moves directions, its translation points."""
    if not _lit(scene, model):
        return False
    view = scene.camera.view_matrix()
    return any(not np.allclose(view @ np.asarray(l.position_w), l.position_w, atol=1e-6)
               for l in _active_lights(scene))


def _eye_not_at_origin(scene: Scene, model: LightingModel) -> bool:
    return Effect.SPECULAR in scene.effects and bool(np.any(np.abs(scene.camera.eye) > 0))


def _directional_light(scene: Scene, model: LightingModel) -> bool:
    return _lit(scene, model) and any(l.type == "directional" for l in _active_lights(scene))


def _spot_light(scene: Scene, model: LightingModel) -> bool:
    return (_lit(scene, model) and Effect.SPOT in scene.effects
            and any(l.type == "spot" for l in _active_lights(scene)))


def _spot_ambient(scene: Scene, model: LightingModel) -> bool:
    return (Effect.SPOT in scene.effects and Effect.AMBIENT in scene.effects
            and any(l.type == "spot" and _nonzero(l.ambient) for l in _active_lights(scene))
            and any(_nonzero(o.material.ambient) for o in scene.objects))


def _attenuated(scene: Scene, model: LightingModel) -> bool:
    return Effect.ATTENUATION in scene.effects and any(
        l.type != "directional" and l.attenuation != (1.0, 0.0, 0.0) for l in _active_lights(scene))


def _quadratic_attenuation(scene: Scene, model: LightingModel) -> bool:
    return Effect.ATTENUATION in scene.effects and any(
        l.type != "directional" and l.attenuation[2] > 0 for l in _active_lights(scene))


def _shininess_not_one(scene: Scene, model: LightingModel) -> bool:
    return Effect.SPECULAR in scene.effects and any(
        _nonzero(o.material.specular) and o.material.shininess != 1.0 for o in scene.objects)


def _specular_colour_not_diffuse(scene: Scene, model: LightingModel) -> bool:
    return (Effect.SPECULAR in scene.effects and Effect.DIFFUSE in scene.effects
            and any(o.material.specular != o.material.diffuse for o in scene.objects))


def _global_ambient(scene: Scene, model: LightingModel) -> bool:
    return (Effect.AMBIENT in scene.effects and _nonzero(scene.global_ambient)
            and any(_nonzero(o.material.ambient) for o in scene.objects))


def _negative_diffuse_shows(scene: Scene, model: LightingModel) -> bool:
    """An unclamped N.L < 0 darkens what something else lights (an ambient term, another light), and under
    Gouraud shading a negative vertex colour interpolated towards a lit vertex darkens the lit side of the
    terminator. With one light, no ambient and per-fragment or flat shading, the final clamp to [0, 1] makes
    it the black of max(N.L, 0) anyway."""
    return Effect.DIFFUSE in scene.effects and (Effect.AMBIENT in scene.effects or active_light_count(scene) > 1
                                                or model.shading == Shading.GOURAUD)


def _several_lights(scene: Scene, model: LightingModel) -> bool:
    return active_light_count(scene) > 1


# --- conditions under the lighting conventions (grader.spec.conventions) -------------------------------------

def _gated(scene: Scene, model: LightingModel) -> bool:
    return model.conventions.specular_gating == "n_dot_l"


def _ungated(scene: Scene, model: LightingModel) -> bool:
    return model.conventions.specular_gating == "none" and Effect.SPECULAR in scene.effects


def _smooth_edge(light, model: LightingModel) -> bool:
    """The light's spot edge is smooth: the convention asks for it and the light has an inner cone."""
    return model.conventions.spot_edge == "smooth" and light.spot_cos_inner > light.spot_cos_cutoff


def _hard_spot_light(scene: Scene, model: LightingModel) -> bool:
    """A spot light under the hard edge convention (the lecture's cutoff test), where the cutoff mistakes live.
    (Under the smooth convention a spot without an inner cone keeps a hard edge, but an assignment refuses
    such a scene, and the reference compiles the cutoff hooks for the hard convention only.)"""
    return _spot_light(scene, model) and model.conventions.spot_edge == "hard"


def _smooth_spot_light(scene: Scene, model: LightingModel) -> bool:
    return _spot_light(scene, model) and any(l.type == "spot" and _smooth_edge(l, model)
                                             for l in _active_lights(scene))


def _vertex_renormalisation_asked(scene: Scene, model: LightingModel) -> bool:
    """Normalising after the normal matrix is asked for: always per vertex (the normal is lit there), per
    fragment only under renormalize = "vertex_and_fragment"."""
    return model.shading != Shading.PHONG or model.conventions.renormalize == "vertex_and_fragment"


def _fragment_only(scene: Scene, model: LightingModel) -> bool:
    return model.conventions.renormalize == "fragment"


def _normals_not_unit(scene: Scene, model: LightingModel) -> bool:
    """Some world normal model_it @ n is not of unit length (renormalize = "fragment" hands these on)."""
    for obj in scene.objects:
        lengths = _world_normal_lengths(object_geometry(obj))
        if np.any(np.abs(lengths[lengths > 0] - 1.0) > 1e-6):
            return True
    return False


def _interpolated_normals_short(scene: Scene, model: LightingModel) -> bool:
    """What the fragment stage receives is not a unit normal: interpolation shortens normals that vary over a
    triangle, and under renormalize = "fragment" the normal matrix's lengths arrive as they are."""
    return _normals_vary_in_a_triangle(scene, model) or (
        model.conventions.renormalize == "fragment" and _normals_not_unit(scene, model))


def _back_faces_seen(scene: Scene, model: LightingModel) -> bool:
    """Two-sided lighting is asked and an open surface (plane, inline mesh) turns a lit back face to the eye:
    a triangle whose winding faces away from the eye (in world space, mirrored when det(model) < 0). Closed
    meshes hide their back faces behind their front ones."""
    if not (model.conventions.two_sided and _lit(scene, model)):
        return False
    eye = np.asarray(scene.camera.eye, np.float64)
    for obj in scene.objects:
        if obj.mesh.kind not in ("plane", "inline"):
            continue
        g = object_geometry(obj)
        p = g.mesh.positions.astype(np.float64) @ g.model[:3, :3].T + g.model[:3, 3]
        a, b, c = (p[g.mesh.indices.reshape(-1, 3)[:, k]] for k in range(3))
        face = np.cross(b - a, c - a)
        if np.linalg.det(g.model[:3, :3]) < 0:
            face = -face
        if np.any(np.einsum("ij,ij->i", face, a - eye) > 0):
            return True
    return False


def _only(value):
    return frozenset((value,))


# --- the library -----------------------------------------------------------------------------------------------

MISTAKES: tuple[Mistake, ...] = (
    Mistake("no-fragment-renormalize", "Interpolated normal not renormalised",
            "Your normals look unnormalised after interpolation: normalize the normal again in the fragment "
            "shader before you light with it.",
            defines=("MISTAKE_NO_FRAGMENT_RENORMALIZE",), when_shading=Shading.PHONG,
            possible_shading=_only(Shading.PHONG),
            condition=_all(_lit, _interpolated_normals_short),
            convention_hints=(("renormalize", "fragment",
                               "Your normals look unnormalised: normalize the interpolated normal in the fragment "
                               "shader before you light with it (this assignment normalises normals there only)."),)),
    Mistake("no-vertex-renormalize", "Normal not renormalised after the normal matrix",
            "Your lighting changes with the objects' scale: normalize the normal right after multiplying it "
            "by the normal matrix in the vertex shader.",
            defines=("MISTAKE_NO_VERTEX_RENORMALIZE",),
            condition=_all(_vertex_renormalisation_asked, _vertex_lengths_matter)),
    Mistake("model-matrix-normals", "Model matrix used for normals",
            "Your normals are transformed like positions: transform them with the normal matrix (the inverse "
            "transpose of the model matrix, model_it), not with the model matrix.",
            defines=("MISTAKE_MODEL_MATRIX_NORMALS",), condition=_model_matrix_differs),
    Mistake("phong-instead-of-blinn-phong", "Phong specular where Blinn-Phong is asked",
            "Your highlights follow the Phong reflection vector, but this assignment asks for Blinn-Phong: use "
            "the half vector H = normalize(L + V) and pow(max(dot(N, H), 0.0), shininess).",
            specular=SpecularModel.PHONG, when_specular=SpecularModel.BLINN_PHONG,
            possible_specular=_only(SpecularModel.PHONG)),
    Mistake("blinn-phong-instead-of-phong", "Blinn-Phong specular where Phong is asked",
            "Your highlights follow the Blinn-Phong half vector, but this assignment asks for Phong: use "
            "R = reflect(-L, N) and pow(max(dot(R, V), 0.0), shininess).",
            specular=SpecularModel.BLINN_PHONG, when_specular=SpecularModel.PHONG,
            possible_specular=_only(SpecularModel.BLINN_PHONG)),
    Mistake("gouraud-instead-of-phong", "Gouraud shading where Phong shading is asked",
            "Your lighting looks computed per vertex and interpolated: pass the position and normal to the "
            "fragment shader and compute the lighting there.",
            shading=Shading.GOURAUD, when_shading=Shading.PHONG,
            possible_shading=_only(Shading.GOURAUD), condition=_varies_over_surface),
    Mistake("flat-instead-of-gouraud", "Flat shading where Gouraud shading is asked",
            "Your triangles have one colour each: let the vertex colour be interpolated (no `flat` qualifier "
            "on the varying) instead of using one vertex's colour.",
            shading=Shading.FLAT, when_shading=Shading.GOURAUD,
            possible_shading=_only(Shading.FLAT), condition=_varies_over_surface),
    Mistake("specular-not-gated", "Specular not gated by N.L",
            "Your highlights also appear on surfaces facing away from the light: add the specular term only "
            "where dot(N, L) > 0.",
            defines=("MISTAKE_SPECULAR_NOT_GATED",), condition=_all(_has(Effect.SPECULAR), _gated)),
    Mistake("no-clamp-diffuse", "Diffuse cosine not clamped",
            "The side facing away from the light is darker than the ambient term alone: clamp the diffuse "
            "cosine with max(dot(N, L), 0.0).",
            # a student who leaves N.L unclamped leaves the vertex colour unclamped too: it is interpolated as is
            defines=("MISTAKE_NO_CLAMP_NDOTL",), gouraud_defines=("CLAMP_AFTER_INTERPOLATION",),
            condition=_negative_diffuse_shows),
    Mistake("no-clamp-specular", "Specular cosine not clamped",
            "Parts of your lit surfaces turn black: clamp the specular cosine with max(..., 0.0) before "
            "pow(), because pow of a negative number is undefined (NaN on many GPUs).",
            # Phong only: Blinn-Phong's N.H = (N.L + N.V) / |L + V| is > 0 wherever the gate N.L > 0 holds on a
            # surface facing the eye, so its unclamped pow() never sees a negative base there.
            defines=("MISTAKE_NO_CLAMP_SPECULAR",), when_specular=SpecularModel.PHONG),
    Mistake("light-in-eye-space", "Light and surface vectors in different spaces",
            "Your light seems to be in another space than the surface: bring the light position, the position "
            "and the normal into the same space (all world or all eye space) before computing L.",
            defines=("MISTAKE_LIGHT_EYE_SPACE",), condition=_view_moves_lights),
    Mistake("light-direction-reversed", "Light direction reversed",
            "Your surfaces are lit from the opposite side: L must point from the surface towards the light, "
            "normalize(light.position.xyz - P), not P - light position.",
            defines=("MISTAKE_LIGHT_REVERSED",), condition=_lit),
    Mistake("reflect-wrong-sign", "Reflection of L instead of -L",
            "Your highlights are mirrored: reflect() expects the incident direction, so use R = reflect(-L, N).",
            defines=("MISTAKE_REFLECT_SIGN",), when_specular=SpecularModel.PHONG,
            possible_specular=_only(SpecularModel.PHONG)),
    Mistake("eye-vector-reversed", "Eye vector reversed",
            "Your highlights are in the wrong place: the view vector must point from the surface towards the "
            "eye, V = normalize(eye_position - P).",
            defines=("MISTAKE_EYE_REVERSED",), condition=_has(Effect.SPECULAR)),
    Mistake("eye-at-origin", "Eye assumed at the origin",
            "Your view vector assumes the eye at the origin: V = normalize(-P) only holds in eye space, in "
            "world space use V = normalize(eye_position - P).",
            defines=("MISTAKE_EYE_AT_ORIGIN",), condition=_eye_not_at_origin),
    Mistake("directional-as-point", "Directional light treated as a point light",
            "Your directional light behaves like a point light: when position.w is 0, position.xyz already is "
            "the direction towards the light, so do not subtract P from it.",
            defines=("MISTAKE_DIRECTIONAL_AS_POINT",), condition=_directional_light),
    Mistake("spot-angle-vs-cosine", "Spot cone tested with an angle against a cosine",
            "Your spot cone has the wrong size: compare the cosine dot(-L, spot_direction) with "
            "spot_cos_cutoff directly, not its angle acos(...).",
            defines=("MISTAKE_SPOT_ANGLE",), condition=_hard_spot_light),
    Mistake("spot-inverted", "Spot cone test inverted",
            "Your spot light lights the outside of its cone: a point is inside when "
            "dot(-L, spot_direction) > spot_cos_cutoff.",
            defines=("MISTAKE_SPOT_INVERTED",), condition=_hard_spot_light),
    Mistake("spot-on-ambient", "Spot cone applied to the ambient term",
            "Your spot cone also cuts off the light's ambient term: apply the spot factor to the diffuse and "
            "specular terms only.",
            defines=("MISTAKE_SPOT_AMBIENT",), condition=_spot_ambient),
    Mistake("no-attenuation", "Attenuation missing",
            "Your point and spot lights do not fade with distance: multiply their terms by "
            "1 / (atten_constant + atten_linear * d + atten_quadratic * d * d).",
            defines=("MISTAKE_NO_ATTENUATION",), condition=_attenuated),
    Mistake("attenuation-linear-d", "Attenuation with d instead of d squared",
            "Your lights fade too slowly with distance: the quadratic attenuation factor multiplies d * d, "
            "not d.",
            defines=("MISTAKE_ATTENUATION_LINEAR",), condition=_quadratic_attenuation),
    Mistake("half-vector-not-normalized", "Half vector not normalised",
            "Your Blinn-Phong highlights are too big and bright: normalize the half vector, "
            "H = normalize(L + V).",
            defines=("MISTAKE_HALF_NOT_NORMALIZED",), when_specular=SpecularModel.BLINN_PHONG,
            possible_specular=_only(SpecularModel.BLINN_PHONG)),
    Mistake("shininess-ignored", "Shininess ignored",
            "Your highlights are all equally broad: raise the specular cosine to the material's shininess, "
            "pow(cos, shininess).",
            defines=("MISTAKE_SHININESS_IGNORED",), condition=_shininess_not_one),
    Mistake("specular-diffuse-colour", "Highlight in the material's diffuse colour",
            "Your highlights take the surface's colour: multiply the specular term by the material's specular "
            "colour, not its diffuse colour.",
            defines=("MISTAKE_SPECULAR_DIFFUSE_COLOUR",), condition=_specular_colour_not_diffuse),
    Mistake("global-ambient-missing", "Global ambient missing",
            "Your ambient light is too dark: add the global ambient colour to the lights' ambient terms "
            "before multiplying by the material's ambient colour.",
            defines=("MISTAKE_NO_GLOBAL_AMBIENT",), condition=_global_ambient),
    Mistake("first-light-only", "Only the first light used",
            "Only one light seems to reach your surfaces: loop over all lights_count lights and add up their "
            "contributions.",
            defines=("MISTAKE_FIRST_LIGHT_ONLY",), condition=_several_lights),
    # --- mistakes that exist under a lighting convention only (grader.spec.conventions) ---
    Mistake("specular-gated", "Specular gated by N.L where it is not",
            "Your highlights stop where dot(N, L) <= 0, but this assignment does not gate the specular term: add "
            "it wherever its cosine is positive, without the dot(N, L) > 0 test.",
            defines=("MISTAKE_SPECULAR_GATED",), condition=_ungated),
    Mistake("spot-hard-edge", "Hard spot edge where a smooth one is asked",
            "Your spot light ends in a hard edge: fade it from the inner to the outer cone, intensity = "
            "clamp((theta - cos_outer) / (cos_inner - cos_outer), 0.0, 1.0) with theta = dot(-L, spot_direction).",
            defines=("MISTAKE_SPOT_HARD_EDGE",), condition=_smooth_spot_light),
    Mistake("vertex-renormalized", "Normal normalised before interpolation where it is not",
            "Your normals are normalised in the vertex shader, but this assignment hands the normal matrix's "
            "output on as it is and normalises the interpolated normal in the fragment shader only.",
            defines=("MISTAKE_VERTEX_RENORMALIZED",), when_shading=Shading.PHONG,
            possible_shading=_only(Shading.PHONG),
            condition=_all(_fragment_only, _vertex_lengths_matter)),
    Mistake("one-sided-lighting", "Back faces lit with the front face's normal",
            "The back faces of your surfaces are dark: this assignment lights both sides, so flip the normal "
            "where gl_FrontFacing is false before you light with it.",
            defines=("MISTAKE_ONE_SIDED",), condition=_back_faces_seen),
)

MISTAKES_BY_ID: dict[str, Mistake] = {m.id: m for m in MISTAKES}
assert len(MISTAKES_BY_ID) == len(MISTAKES), "mistake ids must be unique"


def get_mistake(mistake_id: str) -> Mistake:
    try:
        return MISTAKES_BY_ID[mistake_id]
    except KeyError:
        raise KeyError(f"unknown mistake '{mistake_id}': known are {', '.join(MISTAKES_BY_ID)}") from None


def applicable_mistakes(scene: Scene, model: LightingModel | None = None) -> list[Mistake]:
    """The mistakes that can change `scene`'s image under `model`, in registry order."""
    return [m for m in MISTAKES if m.applies(scene, model)]


# --- rendering ---------------------------------------------------------------------------------------------------

def variant_defines(scene: Scene, model: LightingModel, mistake: Mistake) -> Defines:
    """The full define set of a mistake's variant program (reference defines of the variant's model + hooks)."""
    return tuple(sorted({**dict(reference_defines(scene, mistake.variant_model(model))),
                         **dict(mistake.variant_define_pairs(model))}.items()))


def render_mistake(renderer: Renderer, scene: Scene, model: LightingModel | None, mistake: Mistake,
                   size: tuple[int, int] | None = None) -> Frame:
    """Render `scene` as a student's shader with `mistake` would: the reference program plus the mistake's
    defines, with the mistake's model swap, drawn exactly like Renderer.render_reference."""
    model = model or scene.default_model
    variant = mistake.variant_model(model)
    if mistake.defines:
        # Same key as render_reference builds, so this is the program it draws with: bind what the hooks add.
        program = renderer.programs.get(REFERENCE_DIR / "reference.vert", REFERENCE_DIR / "reference.frag",
                                        variant_defines(scene, model, mistake))
        set_uniform(program, "u_view", scene.camera.view_matrix())
    return renderer.render_reference(scene, variant, size=size, extra_defines=mistake.variant_define_pairs(model))


def scene_digest(scene: Scene) -> str:
    """A stable digest of a scene's contents (scenes hold lists, so they are not hashable themselves).
    Memoised for the last scenes asked about (scenes are immutable; each is kept alive while remembered)."""
    hit = _DIGESTS.get(id(scene))
    if hit is not None and hit[0] is scene:
        return hit[1]
    digest = hashlib.sha256(scene.model_dump_json(by_alias=True).encode()).hexdigest()[:32]
    if len(_DIGESTS) >= 256:
        _DIGESTS.pop(next(iter(_DIGESTS)))
    _DIGESTS[id(scene)] = (scene, digest)
    return digest


_DIGESTS: dict[int, tuple[Scene, str]] = {}


DEFAULT_RENDER_SETTINGS = (0, "f4")
"""grader.engine.render.Renderer().settings: no multisampling, float32 colour."""


def variant_key(scene: Scene, model: LightingModel, mistake: Mistake | None, size: tuple[int, int],
                settings: tuple = DEFAULT_RENDER_SETTINGS) -> tuple:
    """Cache key of a variant frame: (scene digest, model, mistake id or "reference", (width, height),
    renderer settings (Renderer.settings: samples, colour format), reference version)."""
    return (scene_digest(scene), str(model), mistake.id if mistake else "reference", tuple(size),
            tuple(settings), reference_version())


__all__ = ["Mistake", "MISTAKES", "MISTAKES_BY_ID", "get_mistake", "applicable_mistakes", "render_mistake",
           "variant_defines", "variant_key", "scene_digest"]
