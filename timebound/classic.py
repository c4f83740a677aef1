"""The classic shading model as a Mitsuba BSDF, ``<bsdf type="classic">``,
and the classic renderers' light, ``<emitter type="classic_light">``.

The model of the Standard Procedural Databases, Tachyon and their peers is a
sum of terms: a diffuse colour, a Phong (or Blinn) highlight of the lights, a
perfect mirror and a transmitted ray. Here every term is one lobe of a proper
BSDF, with ``eval``, ``sample`` and ``pdf`` consistent with each other, so
that Mitsuba's ``path`` renders it (it is the reference) and the timebound
integrator converges to the same image. ``import timebound`` registers it.

Lobes, each weighted by a texture (or a colour, or a float):

* ``diffuse_reflectance`` (``Kd * C``): Lambertian, ``Kd C / pi``;
* ``highlight_reflectance`` (``H``) with ``exponent`` ``n`` (>= 1) and
  ``highlight`` = ``"phong"`` (``cos`` of the angle between the mirror
  direction and ``wo``) or ``"blinn"`` (``cos`` of the half vector's angle to
  the normal): ``H cos^n / pi``. Lit by a point light of intensity
  ``pi I``, it gives ``H cos^n N.L I``: the classic highlight, times the
  cosine a BSDF must carry. Its albedo is at most ``2H / (n + 1)`` for
  Phong (:func:`highlight_albedo`); the highlight is not normalised, as in
  the classic model;
* ``specular_reflectance`` (``Ks``): a perfect mirror, weight ``Ks``;
* ``specular_transmittance`` (``T``): a transmitted ray, weight ``T``,
  refracted by ``ior`` (relative to the outside; ``ior = 1``, the default,
  goes straight through, as Tachyon's transparency does). No Fresnel term
  and no ``1/eta^2`` radiance scaling: the classic ``T * trace(refracted)``.
  Total internal reflection transmits nothing.

The albedo is at most ``Kd + Ks + T`` plus the highlight's (for ``Kd`` the
largest channel): keep it at or below 1 for a path tracer, or energy can
grow from bounce to bounce and the estimate has no finite variance. The
readers scale their weights so (:func:`timebound.scenes.nff.material_to_bsdf`).

The surface is two-sided: the reflection lobes reflect on the side the light
comes from, and transmission crosses to the other. ``ambient`` (Tachyon's
``Ka * C``) is no part of the BSDF: it is the flat term that the timebound
integrator's ``style="whitted"`` adds at every hit (:func:`ambient`), and
what a path tracer computes instead, by interreflection.

Lobes are chosen in proportion to their weights' mean over the channels at
the hit, among those that ``ctx.type_mask`` and ``ctx.component`` allow; a
lobe that is zero everywhere is left out of the flags. ``sample`` of a
smooth lobe returns the pdf of all enabled smooth lobes (one-sample MIS), as
Mitsuba's ``plastic`` does. ``bs.eta`` is 1 even through refraction: without
the ``1/eta^2`` scaling there is nothing for Russian roulette to undo.
"""

from __future__ import annotations

import drjit as dr
import mitsuba as mi
import numpy as np

HIGHLIGHTS = ("phong", "blinn")

#: Component order of the lobes that are present.
_LOBES = ("diffuse", "highlight", "mirror", "transmission")
_LOBE_FLAGS = {
    "diffuse": lambda: mi.BSDFFlags.DiffuseReflection,
    "highlight": lambda: mi.BSDFFlags.GlossyReflection,
    "mirror": lambda: mi.BSDFFlags.DeltaReflection,
    "transmission": lambda: mi.BSDFFlags.DeltaTransmission,
}


#: Lobe (or ``"ambient"``) -> its property.
_PARAMETERS = {"diffuse": "diffuse_reflectance", "highlight": "highlight_reflectance",
               "mirror": "specular_reflectance", "transmission": "specular_transmittance",
               "ambient": "ambient"}


def highlight_albedo(weight: float, exponent: float, model: str = "phong") -> float:
    """The most a highlight lobe of this weight and exponent reflects:
    ``weight * 2 / (n + 1)`` for Phong (the cosine lobe's integral over the
    sphere, times 1/pi), ``weight * 8 / (n + 1)`` for Blinn (its
    half-vector lobe maps to directions with a Jacobian of at most 4)."""
    return weight * (2.0 if model == "phong" else 8.0) / (exponent + 1.0)


class _Fixed:
    """The numbers, names and flags a classic object is made with, held as
    one value. Dr.Jit's traversal of a frozen wave's inputs visits every
    value in the ``__dict__`` of each Python object it meets (the arrays,
    which the kernels read, and the rest, to record anew when they change),
    at every wave, 2-3 microseconds a value: on ``sc98.dat`` the values of
    its 7 classic BSDFs and 2 lights took 0.25 ms of the 0.95 that each
    wave spent traversing the scene. Set once, by the constructor; equal
    and hashed by value."""

    __slots__ = ("_values",)

    def __init__(self, **values):
        object.__setattr__(self, "_values", values)

    def __getattr__(self, name):
        try:
            return self._values[name]
        except KeyError:
            raise AttributeError(name) from None

    def __setattr__(self, name, value):
        raise AttributeError(f"{name}: set by the constructor of the classic object")

    def __eq__(self, other):
        return isinstance(other, _Fixed) and other._values == self._values

    def __hash__(self):
        return hash(tuple(sorted(self._values.items())))


def _fixed(name: str, doc: str) -> property:
    """A read-only attribute held in the object's ``fixed`` (a _Fixed)."""
    return property(lambda self: getattr(self.fixed, name), doc=doc)


class ClassicBSDF(mi.BSDF):
    """Diffuse + highlight + mirror + transmission, two-sided."""

    exponent = _fixed("exponent", "The highlight's exponent.")
    highlight_model = _fixed("highlight_model", "The highlight's model (HIGHLIGHTS).")
    ior = _fixed("ior", "The index of refraction (1: straight through).")
    present = _fixed("present", "The lobes of non-zero weight, in _LOBES order.")
    has_ambient = _fixed("has_ambient", "Whether the ambient term is non-zero.")
    straight_through = _fixed("straight_through",
                              "Whether transmitted light goes straight through (ior 1).")

    def __init__(self, props: mi.Properties):
        super().__init__(props)
        self.textures = {
            "diffuse": props.get_texture("diffuse_reflectance", 0.5),
            "highlight": props.get_texture("highlight_reflectance", 0.0),
            "mirror": props.get_texture("specular_reflectance", 0.0),
            "transmission": props.get_texture("specular_transmittance", 0.0),
        }
        self.ambient_texture = props.get_texture("ambient", 0.0)
        exponent = float(props.get("exponent", 30.0))
        highlight_model = str(props.get("highlight", "phong"))
        ior = float(props.get("ior", 1.0))
        if not exponent >= 1.0 or exponent == float("inf"):
            raise ValueError(f"classic BSDF: exponent must be a finite number >= 1, "
                             f"got {exponent!r}")
        if highlight_model not in HIGHLIGHTS:
            raise ValueError(f"classic BSDF: highlight must be one of {HIGHLIGHTS}, "
                             f"got {highlight_model!r}")
        if not 0.0 < ior < float("inf"):
            raise ValueError(f"classic BSDF: ior must be a positive finite number, "
                             f"got {ior!r}")
        present = tuple(lobe for lobe in _LOBES if self.textures[lobe].mean() > 0.0)
        self.fixed = _Fixed(exponent=exponent, highlight_model=highlight_model, ior=ior,
                            present=present,
                            has_ambient=bool(self.ambient_texture.mean() > 0.0),
                            straight_through="transmission" in present and ior == 1.0)
        two_sided = mi.BSDFFlags.FrontSide | mi.BSDFFlags.BackSide
        self.m_components = [_LOBE_FLAGS[lobe]() | two_sided for lobe in self.present]
        flags = mi.BSDFFlags.Empty
        for component in self.m_components:
            flags |= component
        self.m_flags = flags
        #: The materials of the shapes when the BSDF stands for several
        #: (:func:`share_materials`); None: the textures and numbers above.
        self.table: MaterialTable | None = None

    # ---- the material at the hit ---------------------------------------------
    def weight(self, lobe: str, si, active) -> mi.Color3f:
        """The weight (texture value) of ``lobe`` or of ``"ambient"`` at the hit."""
        return self._material(si, active)[0](lobe)

    def _material(self, si, active):
        """The material at the hits, as two functions: lobe (or
        ``"ambient"``) -> weight, and ``"exponent"``/``"ior"`` -> number (a
        Python float when unshared). A shared BSDF finds its row once."""
        if self.table is None:
            return (lambda lobe: self.texture(lobe).eval(si, active)), \
                (lambda name: getattr(self, name))
        row, known = self.table.row(si, active)
        return (lambda lobe: self.table.colour(lobe, row, known)), \
            (lambda name: self.table.number(name, row, known))

    def texture(self, lobe: str) -> mi.Texture:
        """The texture of ``lobe`` or of ``"ambient"`` (of this material's
        own; a shared BSDF's are in its table)."""
        return self.ambient_texture if lobe == "ambient" else self.textures[lobe]

    def kind(self) -> tuple:
        """What the code of this BSDF depends on: its lobes, highlight model,
        straight-through transmission and ambient term. BSDFs of one kind
        differ only in their textures' values and their numbers."""
        return (tuple(self.present), self.highlight_model, self.straight_through,
                self.has_ambient)

    def is_constant(self) -> bool:
        """Whether every texture is the same everywhere (no image, no wood)."""
        return all(not self.texture(lobe).is_spatially_varying() for lobe in _PARAMETERS)

    # ---- lobe selection ----------------------------------------------------
    def _enabled(self, ctx: mi.BSDFContext) -> dict:
        """The present lobes that the context allows, by name."""
        enabled = {}
        for index, lobe in enumerate(self.present):
            allowed = mi.has_flag(ctx.type_mask, _LOBE_FLAGS[lobe]())
            if ctx.component != 0xFFFFFFFF:
                allowed = allowed and ctx.component == index
            if allowed:
                enabled[lobe] = index
        return enabled

    @staticmethod
    def _weights(enabled: dict, weight_of) -> dict:
        """Each enabled lobe's weight at the hit, evaluated once per call
        (the lobe probabilities and the lobes' values both need it)."""
        return {lobe: weight_of(lobe) for lobe in enabled}

    @staticmethod
    def _probabilities(weights: dict) -> dict:
        """Selection probability of each enabled lobe at the hit."""
        means = {lobe: dr.maximum(dr.mean(w), 0.0) for lobe, w in weights.items()}
        total = mi.Float(0.0)
        for m in means.values():
            total += m
        inv = dr.select(total > 0.0, dr.rcp(total), 0.0)
        return {lobe: m * inv for lobe, m in means.items()}

    # ---- smooth lobes --------------------------------------------------------
    def _highlight(self, n, wi, wo):
        """(cos^n value, pdf of wo) of the highlight lobe of exponent ``n``
        in the flipped frame."""
        if self.highlight_model == "phong":
            r = mi.Vector3f(-wi.x, -wi.y, wi.z)
            cos_a = dr.dot(r, wo)
            lobe = dr.power(dr.maximum(cos_a, 0.0), n)
            pdf = (n + 1.0) * dr.inv_two_pi * lobe
        else:
            h = dr.normalize(wi + wo)
            lobe = dr.power(dr.maximum(h.z, 0.0), n)
            pdf = (n + 1.0) * dr.inv_two_pi * lobe / (4.0 * dr.maximum(dr.dot(wo, h), 1e-12))
        return lobe, pdf

    def _eval_pdf_smooth(self, weights, prob, n, wi, wo, active):
        """Sum of the enabled smooth lobes' f*cos, and their mixture pdf,
        for flipped-frame directions (wi.z >= 0)."""
        value = mi.Color3f(0.0)
        pdf = mi.Float(0.0)
        upper = active & (wo.z > 0.0) & (wi.z > 0.0)
        if "diffuse" in weights:
            value += weights["diffuse"] * (dr.inv_pi * wo.z)
            pdf += prob["diffuse"] * (dr.inv_pi * wo.z)
        if "highlight" in weights:
            lobe, lobe_pdf = self._highlight(n, wi, wo)
            value += weights["highlight"] * (dr.inv_pi * lobe * wo.z)
            pdf += prob["highlight"] * lobe_pdf
        return dr.select(upper, value, 0.0), dr.select(upper, pdf, 0.0)

    @staticmethod
    def _flipped(si, wo):
        """wi and wo in the frame whose +z is on the side wi comes from."""
        wi = mi.Vector3f(si.wi.x, si.wi.y, dr.abs(si.wi.z))
        return wi, mi.Vector3f(wo.x, wo.y, dr.mulsign(wo.z, si.wi.z))

    def eval_pdf(self, ctx, si, wo, active=True):
        enabled = self._enabled(ctx)
        if not ("diffuse" in enabled or "highlight" in enabled):
            return mi.Color3f(0.0), mi.Float(0.0)
        weight_of, number_of = self._material(si, active)
        weights = self._weights(enabled, weight_of)
        prob = self._probabilities(weights)
        wi_f, wo_f = self._flipped(si, wo)
        return self._eval_pdf_smooth(weights, prob, self._exponent(enabled, number_of), wi_f,
                                     wo_f, active)

    @staticmethod
    def _exponent(enabled, number_of):
        """The highlight's exponent at the hit, where the highlight is enabled."""
        return number_of("exponent") if "highlight" in enabled else None

    def eval(self, ctx, si, wo, active=True):
        return self.eval_pdf(ctx, si, wo, active)[0]

    def eval_diffuse_reflectance(self, si, active=True):
        """Kd·C alone (the default would add the highlight seen along the
        normal): the albedo that reconstruction demodulates by."""
        return self.weight("diffuse", si, active)

    def pdf(self, ctx, si, wo, active=True):
        return self.eval_pdf(ctx, si, wo, active)[1]

    # ---- sampling ------------------------------------------------------------
    def sample(self, ctx, si, sample1, sample2, active=True):
        enabled = self._enabled(ctx)
        bs = dr.zeros(mi.BSDFSample3f)
        bs.eta = 1.0
        if not enabled:
            return bs, mi.Color3f(0.0)
        weight_of, number_of = self._material(si, active)
        weights = self._weights(enabled, weight_of)
        prob = self._probabilities(weights)
        n = self._exponent(enabled, number_of)
        wi_f = mi.Vector3f(si.wi.x, si.wi.y, dr.abs(si.wi.z))
        wo_f = mi.Vector3f(0.0, 0.0, 1.0)
        weight = mi.Color3f(0.0)
        pdf = mi.Float(0.0)
        sampled_type = mi.UInt32(0)
        component = mi.UInt32(0)
        smooth = mi.Bool(False)
        start = mi.Float(0.0)
        for lobe, index in enabled.items():
            chosen = active & (sample1 >= start) & (sample1 < start + prob[lobe])
            start = start + prob[lobe]
            if lobe == "diffuse":
                wo_f[chosen] = mi.warp.square_to_cosine_hemisphere(sample2)
                smooth |= chosen
            elif lobe == "highlight":
                wo_f[chosen] = self._sample_highlight(n, wi_f, sample2)
                smooth |= chosen
            elif lobe == "mirror":
                wo_f[chosen] = mi.Vector3f(-wi_f.x, -wi_f.y, wi_f.z)
                weight[chosen] = weights["mirror"] / prob[lobe]
                pdf[chosen] = prob[lobe]
            else:
                wo_t, ok = self._transmit(si, wi_f, number_of)
                chosen &= ok
                wo_f[chosen] = wo_t
                weight[chosen] = weights["transmission"] / prob[lobe]
                pdf[chosen] = prob[lobe]
            sampled_type[chosen] = mi.UInt32(+_LOBE_FLAGS[lobe]())
            component[chosen] = index
        if "diffuse" in enabled or "highlight" in enabled:
            value, smooth_pdf = self._eval_pdf_smooth(weights, prob, n, wi_f, wo_f, smooth)
            smooth &= smooth_pdf > 0.0
            weight[smooth] = value / smooth_pdf
            pdf[smooth] = smooth_pdf
        valid = active & (pdf > 0.0) & (wi_f.z > 0.0)
        bs.wo = mi.Vector3f(wo_f.x, wo_f.y, dr.mulsign(wo_f.z, si.wi.z))
        bs.pdf = dr.select(valid, pdf, 0.0)
        bs.sampled_type = dr.select(valid, sampled_type, 0)
        bs.sampled_component = component
        return bs, dr.select(valid, weight, 0.0)

    def _sample_highlight(self, n, wi, sample2):
        """A direction from the highlight lobe of exponent ``n`` (flipped frame)."""
        cos_a = dr.power(sample2.x, 1.0 / (n + 1.0))
        sin_a = dr.safe_sqrt(1.0 - dr.square(cos_a))
        sin_p, cos_p = dr.sincos(dr.two_pi * sample2.y)
        local = mi.Vector3f(sin_a * cos_p, sin_a * sin_p, cos_a)
        if self.highlight_model == "phong":
            return mi.Frame3f(mi.Vector3f(-wi.x, -wi.y, wi.z)).to_world(local)
        return mi.reflect(wi, local)

    def _transmit(self, si, wi, number_of):
        """The transmitted direction in the flipped frame (it leaves through
        -z), and whether there is one (none at total internal reflection).
        ``si.wi.z > 0``: the ray comes from the normal's side, the outside,
        and enters the medium."""
        if self.straight_through:
            return -wi, mi.Bool(True)
        ior = number_of("ior")
        eta = dr.select(si.wi.z > 0.0, ior, dr.rcp(ior))
        inv_eta = dr.rcp(eta)
        cos_t2 = 1.0 - dr.square(inv_eta) * (1.0 - dr.square(wi.z))
        cos_t = dr.safe_sqrt(cos_t2)
        return mi.Vector3f(-wi.x * inv_eta, -wi.y * inv_eta, -cos_t), cos_t2 > 0.0

    def traverse(self, callback):
        for lobe, name in _PARAMETERS.items():
            if self.table is not None:      # one colour per material, in place
                callback.put(name, self.table.colours[lobe], mi.ParamFlags.Differentiable)
            elif lobe != "ambient":
                callback.put(name, self.textures[lobe], mi.ParamFlags.Differentiable)

    def to_string(self):
        if self.table is not None:
            return (f"ClassicBSDF[lobes={self.present}, highlight={self.highlight_model!r}, "
                    f"shared by {self.table.shapes} shapes of {self.table.materials} "
                    f"materials]")
        return (f"ClassicBSDF[lobes={self.present}, exponent={self.exponent}, "
                f"highlight={self.highlight_model!r}, ior={self.ior}]")


class MaterialTable:
    """The colours and numbers of several classic materials of one kind
    (:meth:`ClassicBSDF.kind`), and which material each shape has.

    A wave's graph calls a BSDF's Python once per BSDF object: on Tachyon's
    ``sc98.dat`` (11 classic materials) that was half of a small wave's
    time. One BSDF per kind that looks its weights up per lane, by the
    registry index of the shape hit, gives the same image with one call.
    Only materials whose textures are constants share: a varying texture
    (an image, Tachyon's wood) would be a call nested in the BSDF's, which
    costs more than the calls it saves (on ``sc98.dat``, twice the wave).
    """

    #: Its arrays, for Dr.Jit's traversal (a frozen wave reads them).
    DRJIT_STRUCT = {"row_of_shape": mi.UInt32, "colours": dict, "numbers": dict}

    def __init__(self, members: list[tuple[mi.Shape, ClassicBSDF]]):
        # Only their values: a wave's graph calls every BSDF alive, used or not.
        materials = list({id(bsdf): bsdf for _, bsdf in members}.values())
        row_of = {id(bsdf): row for row, bsdf in enumerate(materials)}
        shape_ids = [registry_index(mi.ShapePtr(shape)) for shape, _ in members]
        rows = np.zeros(max(shape_ids) + 1, dtype=np.uint32)
        rows[shape_ids] = [row_of[id(bsdf)] for _, bsdf in members]
        self.row_of_shape = mi.UInt32(rows)
        nowhere = dr.zeros(mi.SurfaceInteraction3f)
        self.colours = {lobe: mi.Color3f(np.concatenate(
            [np.array(bsdf.texture(lobe).eval(nowhere)) for bsdf in materials], axis=1))
            for lobe in _PARAMETERS}
        self.numbers = {name: mi.Float([getattr(bsdf, name) for bsdf in materials])
                        for name in ("exponent", "ior")}
        self.shapes, self.materials = len(members), len(materials)

    def row(self, si, active):
        """(the material's row, whether the shape is in the table) at the hits."""
        shape = dr.reinterpret_array(mi.UInt32, si.shape)
        known = active & (shape < dr.width(self.row_of_shape))
        return dr.gather(mi.UInt32, self.row_of_shape, shape, known), known

    def colour(self, lobe: str, row, known) -> mi.Color3f:
        return dr.gather(mi.Color3f, self.colours[lobe], row, known)

    def number(self, name: str, row, known) -> mi.Float:
        # 1 where unknown: an exponent and an ior must stay finite and positive.
        return dr.select(known, dr.gather(mi.Float, self.numbers[name], row, known), 1.0)


def registry_index(pointer) -> int:
    """The registry index that a one-element pointer array holds
    (``mi.ShapePtr(shape)``: what ``si.shape`` holds for hits on it)."""
    return int(dr.reinterpret_array(mi.UInt32, pointer)[0])


def share_materials(scene: mi.Scene) -> int:
    """Give the shapes of ``scene`` one classic BSDF per kind of material
    (:class:`MaterialTable`) in place of one per material, where the
    materials' textures are constants. The image is unchanged. Returns how
    many BSDFs it replaced. ``timebound.load`` does this for the files it
    reads; a shared BSDF's parameters (``mi.traverse``) are its colours,
    one per material."""
    groups: dict[tuple, list] = {}
    for shape in scene.shapes():
        bsdf = shape.bsdf()
        if isinstance(bsdf, ClassicBSDF) and bsdf.table is None and bsdf.is_constant():
            groups.setdefault(bsdf.kind(), []).append((shape, bsdf))
    replaced = 0
    for (lobes, highlight, straight_through, has_ambient), members in groups.items():
        distinct = {id(bsdf) for _, bsdf in members}
        if len(distinct) < 2:
            continue
        example = members[0][1]
        # Placeholders of the same kind: the table supplies every number.
        shared = mi.load_dict({"type": "classic", "highlight": highlight,
                               "ior": example.ior if not straight_through else 1.0,
                               **{_PARAMETERS[lobe]: 1.0 if lobe in lobes else 0.0
                                  for lobe in _LOBES},
                               "ambient": 1.0 if has_ambient else 0.0})
        shared.table = MaterialTable(members)
        for shape, _ in members:
            shape.set_bsdf(shared)
        replaced += len(distinct)
    return replaced


class ClassicLight(mi.Emitter):
    """The classic renderers' point light: ``<emitter type="classic_light">``.

    A surface facing it receives ``irradiance / (c + l d + q d^2)`` at
    distance ``d`` (properties ``constant``, ``linear``, ``quadratic``:
    1, 0, 0 by default, so no falloff at all, as in the SPD and in Tachyon
    without ATTENUATION). With a ``direction``, a spot light: full inside
    ``beam_width`` degrees of its axis, falling linearly in angle to zero at
    ``cutoff_angle``, as Mitsuba's ``spot`` and Tachyon's SPOTLIGHT. A delta
    light: only light sampling reaches it (``path`` and timebound do); it
    emits no rays (``sample_ray`` refuses), since a light that does not fall
    off has no finite power.
    """

    attenuation = _fixed("attenuation", "(constant, linear, quadratic) falloff terms.")
    spot = _fixed("spot", "Whether it is a spot light.")
    cutoff = _fixed("cutoff", "A spot's cut-off angle (radians; None: not a spot).")
    beam = _fixed("beam", "A spot's beam width (radians; None: not a spot).")

    def __init__(self, props: mi.Properties):
        super().__init__(props)
        position = props.get("position", mi.ScalarPoint3f(0.0, 0.0, 0.0))
        at = tuple(float(v) for v in mi.ScalarPoint3f(position))
        self.position = mi.Point3f(*at)
        self.irradiance = props.get_emissive_texture("irradiance", 1.0)
        attenuation = tuple(float(props.get(name, default)) for name, default in
                            (("constant", 1.0), ("linear", 0.0), ("quadratic", 0.0)))
        c, l, q = attenuation
        if not all(v >= 0.0 and v < float("inf") for v in attenuation) or c + l + q == 0:
            raise ValueError(f"classic_light: constant, linear and quadratic must be finite, "
                             f">= 0 and not all 0, got {attenuation}")
        spot = "direction" in props
        cutoff = beam = None
        if spot:
            axis = mi.ScalarVector3f(props["direction"])
            if not dr.norm(axis) > 0:
                raise ValueError("classic_light: direction must not be zero")
            self.axis = mi.Vector3f(dr.normalize(axis))
            cutoff = float(dr.deg2rad(float(props.get("cutoff_angle", 20.0))))
            beam = min(float(dr.deg2rad(float(props.get("beam_width", 15.0)))), cutoff)
        self.fixed = _Fixed(position=at, attenuation=attenuation, spot=spot, cutoff=cutoff,
                            beam=beam)
        self.m_flags = mi.EmitterFlags.DeltaPosition

    @property
    def scalar_position(self) -> mi.ScalarPoint3f:
        return mi.ScalarPoint3f(*self.fixed.position)

    def _falloff(self, it, to_light, dist):
        c, l, q = self.attenuation
        weight = dr.rcp(c + l * dist + q * dr.square(dist))
        if self.spot:
            angle = dr.acos(dr.clip(-dr.dot(to_light, self.axis), -1.0, 1.0))
            ramp = (self.cutoff - angle) / max(self.cutoff - self.beam, 1e-7)
            weight *= dr.clip(ramp, 0.0, 1.0)
        return weight

    def sample_direction(self, it, sample, active=True):
        ds = dr.zeros(mi.DirectionSample3f)
        ds.p = self.position
        ds.time = it.time
        ds.pdf = 1.0
        ds.delta = True
        ds.emitter = mi.EmitterPtr(self)
        offset = ds.p - it.p
        ds.dist = dr.norm(offset)
        ds.d = offset / ds.dist
        si = dr.zeros(mi.SurfaceInteraction3f)
        si.wavelengths = it.wavelengths
        value = self.irradiance.eval(si, active) * self._falloff(it, ds.d, ds.dist)
        return ds, dr.select(active, value, 0.0)

    def pdf_direction(self, it, ds, active=True):
        return mi.Float(0.0)

    def eval_direction(self, it, ds, active=True):
        si = dr.zeros(mi.SurfaceInteraction3f)
        return self.irradiance.eval(si, active) * self._falloff(it, ds.d, ds.dist)

    def eval(self, si, active=True):
        return mi.Color3f(0.0)

    def sample_ray(self, time, sample1, sample2, sample3, active=True):
        raise RuntimeError("classic_light emits no rays: a light that does not fall off has "
                           "no finite power (use Mitsuba's point light for light tracing)")

    def bbox(self):
        return mi.ScalarBoundingBox3f(self.scalar_position)

    def traverse(self, callback):
        callback.put("irradiance", self.irradiance, mi.ParamFlags.Differentiable)

    def to_string(self):
        return (f"ClassicLight[position={list(self.scalar_position)}, "
                f"attenuation={self.attenuation}, spot={self.spot}]")


class TachyonWood(mi.Texture):
    """Tachyon's wood (TEXFUNC 4): ``<texture type="tachyon_wood">``.

    Rings about the texture's y axis in world space: with ``p`` the hit
    point relative to ``center`` and divided by ``scale`` (per axis), the
    ring coordinate is ``sqrt(x^2 + z^2) + 3 sin(20 atan(x / z) + y / 150)``
    rounded down after adding 0.5; of every 60 rings the first 40 are
    yellow-green (0.8, 1, 0.2), the rest black, as in Tachyon, whatever the
    material's colour. ``weight`` scales it (the diffuse weight Kd).
    """

    LIGHT = (0.8, 1.0, 0.2)
    weight = _fixed("weight", "The scale of its colour (the diffuse weight).")

    def __init__(self, props: mi.Properties):
        super().__init__(props)
        center = tuple(float(v) for v in mi.ScalarVector3f(props.get("center",
                                                                       mi.ScalarVector3f(0.0))))
        scale = tuple(float(v) for v in mi.ScalarVector3f(props.get("scale",
                                                                     mi.ScalarVector3f(1.0))))
        if not all(abs(v) > 0 for v in scale):
            raise ValueError(f"tachyon_wood: scale must not be zero, got {list(scale)}")
        self.fixed = _Fixed(center=center, scale=scale, weight=float(props.get("weight", 1.0)))

    @property
    def center(self) -> mi.ScalarVector3f:
        return mi.ScalarVector3f(*self.fixed.center)

    @property
    def scale(self) -> mi.ScalarVector3f:
        return mi.ScalarVector3f(*self.fixed.scale)

    def eval(self, si, active=True):
        p = (mi.Vector3f(si.p) - self.center) / self.scale
        angle = dr.select(p.z == 0.0, 0.5 * dr.pi, dr.atan(p.x / p.z))
        ring = dr.sqrt(dr.square(p.x) + dr.square(p.z)) + 3.0 * dr.sin(20.0 * angle + p.y / 150.0)
        index = dr.trunc(ring + 0.5)
        grain = index - 60.0 * dr.trunc(index / 60.0)     # C's remainder: keeps the sign
        light = mi.Color3f(*self.LIGHT) * self.weight
        return dr.select(active & (grain < 40.0), light, mi.Color3f(0.0))

    def eval_1(self, si, active=True):
        return dr.mean(self.eval(si, active))

    def mean(self):
        return self.weight * sum(self.LIGHT) / 3.0 * 40.0 / 60.0

    def is_spatially_varying(self):
        return True

    def traverse(self, callback):
        pass

    def to_string(self):
        return f"TachyonWood[center={list(self.center)}, scale={list(self.scale)}]"


def ambient(bsdf: mi.BSDFPtr, si: mi.SurfaceInteraction3f, active) -> mi.Color3f:
    """The flat ambient term of the classic BSDFs among ``bsdf`` (zero for
    every other BSDF), for ``style="whitted"``."""
    def term(self, si, active):
        if isinstance(self, ClassicBSDF) and self.has_ambient:
            return self.weight("ambient", si, active)
        return mi.Color3f(0.0)
    return dr.dispatch(bsdf, term, si, active)


def straight_transmittance(bsdf: mi.BSDFPtr, si: mi.SurfaceInteraction3f,
                           active) -> mi.Color3f:
    """What a classic BSDF that transmits straight through (``ior = 1``) lets
    a shadow ray pass; zero for every other BSDF (it blocks). Whether a
    scene has any: ``timebound.analyze(scene).classic_terms``."""
    def term(self, si, active):
        if isinstance(self, ClassicBSDF) and self.straight_through:
            return self.weight("transmission", si, active)
        return mi.Color3f(0.0)
    return dr.dispatch(bsdf, term, si, active)


def register() -> None:
    """Register ``classic``, ``classic_light`` and ``tachyon_wood`` with
    Mitsuba for the current variant."""
    mi.register_bsdf("classic", lambda props: ClassicBSDF(props))
    mi.register_emitter("classic_light", lambda props: ClassicLight(props))
    mi.register_texture("tachyon_wood", lambda props: TachyonWood(props))
