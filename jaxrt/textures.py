"""Textures: any material parameter read from an image or a procedural pattern at the hit's UV.

A texture is bound to a ``(material row, parameter)`` pair
(:func:`with_textures`); :meth:`jaxrt.shading.Surface.param`, through which
every material and integrator reads its parameters, then returns the
texture's value where a hit's material is that row and the table's column
elsewhere. So albedo, reflectance, absorption, any parameter of a kind added
later, can be a texture with no change to a material or an integrator, and a
scene without textures compiles exactly as before (``Scene.textures`` is
``None``, a static fact).

**UVs** (:func:`surface_uv`): triangles with ``Triangles.uvs`` (meshes that
carry them) interpolate them barycentrically; triangles without (the
course box's quads) get planar UVs, the two world coordinates across the
normal's dominant axis (so a texture tiles each axis-aligned wall at one
repeat per world unit); spheres get the longitude-latitude map
``u = 1/2 + atan2(z, x) / 2 pi``, ``v = 1/2 - asin(y) / pi`` of the unit
direction from the centre (``+y`` points down in the course box, so ``v``
grows upwards).

**Lookup**: texel ``(i, j)`` (row, column) of an ``H x W`` image has its
centre at ``u = (j + 1/2) / W``, ``v = 1 - (i + 1/2) / H`` (``v = 0`` is
the bottom row, the OBJ convention); :func:`bilinear` blends the four
nearest centres, ``wrap="repeat"`` tiles the image, ``"clamp"`` holds its
edge texels. Colours are stored linear: :func:`load_texture` decodes sRGB
8-bit images for colours and reads them as they are for data (``colour=False``:
roughness, weights, normal maps). Texels are traced leaves of the scene, so
gradients of a render reach them (a plain gather, differentiable).
"""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from ._types import Array
from .scene import SceneError, pytree_dataclass
from .vec import V3, dot

#: Edge behaviours of image textures.
WRAPS = ("repeat", "clamp")


@pytree_dataclass(static=("wrap",))
class ImageTexture:
    """An image texture: ``texels (H, W, C)`` float32 linear values (``C`` 1 or 3), ``uv_scale (2,)``
    repeats per unit UV, ``wrap`` ``"repeat"`` or ``"clamp"`` (static)."""

    texels: Array
    uv_scale: Array
    wrap: str = "repeat"

    @property
    def channels(self) -> int:
        """``C``, 1 (a scalar parameter) or 3 (a colour)."""
        return self.texels.shape[-1]


@pytree_dataclass
class Checkerboard:
    """A procedural checkerboard: ``colours (2, C)`` (``C`` 1 or 3), ``squares (2,)`` squares per unit UV.

    Square ``(floor(u s_u), floor(v s_v))`` shows ``colours[0]`` when the sum
    of its indices is even, ``colours[1]`` when odd (no filtering: a step)."""

    colours: Array
    squares: Array

    @property
    def channels(self) -> int:
        """``C``, 1 or 3."""
        return self.colours.shape[-1]


@pytree_dataclass(static=("bindings",))
class Textures:
    """The scene's textures: ``maps`` one per binding; ``bindings`` static ``(material row, parameter)`` pairs."""

    maps: tuple
    bindings: tuple = ()


def image_texture(texels, wrap: str = "repeat", uv_scale=(1.0, 1.0)) -> ImageTexture:
    """An :class:`ImageTexture` from linear ``texels`` ``(H, W)``, ``(H, W, 1)`` or ``(H, W, 3)``, validated."""
    a = np.asarray(texels, np.float32)
    if a.ndim == 2:
        a = a[..., None]
    if a.ndim != 3 or a.shape[-1] not in (1, 3) or a.shape[0] < 1 or a.shape[1] < 1:
        raise SceneError(f"texture: texels of shape {a.shape}; give (H, W), (H, W, 1) or (H, W, 3)")
    if not np.all(np.isfinite(a)):
        raise SceneError("texture: texels must be finite; replace NaN and inf values")
    if wrap not in WRAPS:
        raise SceneError(f"texture: wrap {wrap!r}; use one of {', '.join(WRAPS)}")
    scale = np.asarray(uv_scale, np.float32).reshape(-1)
    if scale.shape != (2,) or not np.all(np.isfinite(scale)):
        raise SceneError(f"texture: uv_scale {uv_scale!r}; give two finite numbers (repeats along u and v)")
    return ImageTexture(jnp.asarray(a), jnp.asarray(scale), wrap)


def checkerboard(colour_a, colour_b, squares=(8.0, 8.0)) -> Checkerboard:
    """A :class:`Checkerboard` of two colours (or two numbers) with ``squares`` per unit UV, validated."""
    c = np.asarray([np.atleast_1d(np.asarray(colour_a, np.float32)), np.atleast_1d(np.asarray(colour_b, np.float32))])
    if c.ndim != 2 or c.shape[1] not in (1, 3) or not np.all(np.isfinite(c)):
        raise SceneError(f"texture: checkerboard colours {colour_a!r}, {colour_b!r}; give two finite numbers or "
                         "two RGB triples")
    s = np.asarray(squares, np.float32).reshape(-1)
    if s.shape != (2,) or not np.all(np.isfinite(s)):
        raise SceneError(f"texture: squares {squares!r}; give two finite numbers")
    return Checkerboard(jnp.asarray(c), jnp.asarray(s))


def load_texture(path, colour: bool = True, wrap: str = "repeat", uv_scale=(1.0, 1.0)) -> ImageTexture:
    """An :class:`ImageTexture` from a PNG or EXR file (through :mod:`jaxrt.io`'s readers).

    ``colour=True``: an 8-bit PNG is sRGB-decoded to linear (IEC 61966-2-1,
    colour-science); ``colour=False``: its values are data, ``byte / 255``
    (16-bit: ``/ 65535``). EXR and NPY are linear already. A one-channel
    image gives a scalar texture; an alpha channel is dropped.
    """
    from . import io

    path = Path(path)
    fmt = io.image_format(path)
    if not path.is_file():
        raise SceneError(f"texture: {str(path)!r} does not exist")
    if fmt == ".png":
        import imageio.v3 as iio

        raw = np.asarray(iio.imread(path))
        if raw.ndim == 3 and raw.shape[-1] in (2, 4):
            raw = raw[..., :-1]  # drop alpha
        top = 65535.0 if raw.dtype == np.uint16 else 255.0
        texels = io.decode_srgb(raw * (255.0 / top)) if colour else (raw / top).astype(np.float32)
    else:
        texels = io.load_image(path)
    return image_texture(texels, wrap, uv_scale)


def with_textures(scene, bindings: dict):
    """``scene`` with textures bound: ``{(material row, parameter name): texture}``.

    The parameter must be one of :func:`jaxrt.materials.columns` and the
    texture's channels its size (3 for colours, 1 for numbers). Raises
    :class:`SceneError` naming the binding and the fix.
    """
    from . import materials

    cols = materials.columns()
    maps, keys = [], []
    for (row, name), tex in bindings.items():
        where = f"texture ({row!r}, {name!r})"
        if not isinstance(row, (int, np.integer)) or not (0 <= int(row) < scene.materials.count):
            raise SceneError(f"{where}: material row must be 0..{scene.materials.count - 1}")
        if name == NORMAL:
            if not isinstance(tex, (ImageTexture, GerstnerWaves)) or tex.channels != 3:
                raise SceneError(f"{where}: a normal map is a 3-channel ImageTexture (load_texture(..., "
                                 "colour=False)) or GerstnerWaves")
            maps.append(tex)
            keys.append((int(row), name))
            continue
        if name not in cols:
            raise SceneError(f"{where}: unknown parameter; use one of {', '.join(cols)}, {NORMAL}")
        if not isinstance(tex, (ImageTexture, Checkerboard)):
            raise SceneError(f"{where}: expected an ImageTexture or Checkerboard (image_texture, load_texture, "
                             "checkerboard)")
        if tex.channels != cols[name][1]:
            raise SceneError(f"{where}: a {tex.channels}-channel texture for a parameter of size {cols[name][1]}; "
                             f"give {cols[name][1]} channel(s)")
        maps.append(tex)
        keys.append((int(row), name))
    if len(set(keys)) != len(keys):
        raise SceneError("texture: a (material row, parameter) pair is bound twice; bind each once")
    return scene.replace(textures=Textures(tuple(maps), tuple(keys)) if maps else None)


# ---------------------------------------------------------------------------------------------
# Lookups (on component arrays)


def bilinear(texels: Array, u: Array, v: Array, wrap: str = "repeat") -> tuple[Array, ...]:
    """Bilinear lookup of ``texels (H, W, C)`` at ``(u, v)`` ``(N,)``: ``C`` arrays ``(N,)``.

    Texel centres at ``((j + 1/2) / W, 1 - (i + 1/2) / H)``; ``wrap``
    ``"repeat"`` (indices modulo the size) or ``"clamp"`` (to the edge)."""
    h, w, c = texels.shape
    x = u * w - 0.5
    y = (1.0 - v) * h - 0.5
    x0, y0 = jnp.floor(x), jnp.floor(y)
    fx, fy = x - x0, y - y0
    x0, y0 = x0.astype(jnp.int32), y0.astype(jnp.int32)

    def index(i, n):
        return jnp.mod(i, n) if wrap == "repeat" else jnp.clip(i, 0, n - 1)

    xs, ys = (index(x0, w), index(x0 + 1, w)), (index(y0, h), index(y0 + 1, h))
    flat = texels.reshape(h * w, c)
    out = [0.0] * c
    for yi, wy in zip(ys, (1.0 - fy, fy)):
        for xi, wx in zip(xs, (1.0 - fx, fx)):
            rows = yi * w + xi
            for k in range(c):
                out[k] = out[k] + wy * wx * jnp.take(flat[:, k], rows)
    return tuple(out)


def evaluate(tex, u: Array, v: Array) -> tuple[Array, ...]:
    """The texture's value at ``(u, v)`` ``(N,)``: ``C`` arrays ``(N,)``."""
    if isinstance(tex, Checkerboard):
        odd = jnp.mod(jnp.floor(u * tex.squares[0]) + jnp.floor(v * tex.squares[1]), 2.0) > 0.5
        return tuple(jnp.where(odd, tex.colours[1, k], tex.colours[0, k]) for k in range(tex.channels))
    return bilinear(tex.texels, u * tex.uv_scale[0], v * tex.uv_scale[1], tex.wrap)


def surface_uv(scene, point: V3, normal: V3, prim: Array) -> tuple[Array, Array]:
    """``(u, v)`` ``(N,)`` of hits at ``point`` on primitives ``prim`` (geometric ``normal``): see the module notes."""
    n_tri = scene.triangles.count
    zero = jnp.zeros_like(point.x)
    u = v = zero
    if n_tri:
        tri = scene.triangles
        t = jnp.clip(prim, 0, n_tri - 1)
        if tri.uvs is not None:
            corner = [jnp.take(tri.faces[:, k], t) for k in range(3)]
            p = [V3(*(jnp.take(tri.points[:, a], c) for a in range(3))) for c in corner]
            e1, e2, w = p[1] - p[0], p[2] - p[0], point - p[0]
            d00, d01, d11 = dot(e1, e1), dot(e1, e2), dot(e2, e2)
            d20, d21 = dot(w, e1), dot(w, e2)
            det = d00 * d11 - d01 * d01
            inv = jnp.where(det != 0, 1.0 / jnp.where(det != 0, det, 1.0), 0.0)
            b1 = (d11 * d20 - d01 * d21) * inv
            b2 = (d00 * d21 - d01 * d20) * inv
            b0 = 1.0 - b1 - b2
            uv = [[jnp.take(tri.uvs[:, k], c) for k in range(2)] for c in corner]
            u = b0 * uv[0][0] + b1 * uv[1][0] + b2 * uv[2][0]
            v = b0 * uv[0][1] + b1 * uv[1][1] + b2 * uv[2][1]
        else:  # planar: the two coordinates across the normal's dominant axis
            ax, ay, az = jnp.abs(normal.x), jnp.abs(normal.y), jnp.abs(normal.z)
            x_major = (ax >= ay) & (ax >= az)
            y_major = ~x_major & (ay >= az)
            u = jnp.where(x_major, point.z, point.x)
            v = jnp.where(x_major | ~y_major, -point.y, point.z)
    if scene.has_spheres:
        sph = scene.spheres
        s = jnp.clip(prim - n_tri, 0, sph.count - 1)
        centre = V3(*(jnp.take(sph.center[:, a], s) for a in range(3)))
        inv_r = 1.0 / jnp.take(sph.radius, s)
        d = (point - centre) * inv_r
        su = 0.5 + jnp.arctan2(d.z, d.x) / (2 * jnp.pi)
        sv = 0.5 - jnp.arcsin(jnp.clip(d.y, -1.0, 1.0)) / jnp.pi
        is_sphere = prim >= n_tri
        u, v = jnp.where(is_sphere, su, u), jnp.where(is_sphere, sv, v)
    return u, v


def textured(textures: Textures, name: str, material: Array, uv, value):
    """``value`` (an ``(N,)`` array or a :class:`V3`) with the textures bound to parameter ``name`` applied:
    each bound row's hits take the texture's value at ``uv``."""
    for (row, param), tex in zip(textures.bindings, textures.maps):
        if param != name or name == NORMAL:
            continue
        looked = evaluate(tex, *uv)
        on = material == row
        if isinstance(value, V3):
            value = V3(*(jnp.where(on, t, c) for t, c in zip(looked, value)))
        else:
            value = jnp.where(on, looked[0], value)
    return value




# ---------------------------------------------------------------------------------------------
# Normal maps: tangent-space normals from images and from Gerstner waves

#: The pseudo-parameter a normal map binds to: ``with_textures(scene, {(row, NORMAL): ...})``.
NORMAL = "normal"
#: Gravity (m / s^2) of the deep-water dispersion ``omega^2 = g k`` of the waves.
GRAVITY = 9.81
#: Elevation (sine) a bent mirror direction is raised to above the geometric surface (bend_normal).
BEND_ELEVATION = 0.02


@pytree_dataclass
class GerstnerWaves:
    """A sum of Gerstner (trochoidal) waves over the UV plane, as a tangent-space normal map.

    ``directions (K, 2)`` unit travel directions in UV, ``wavelengths (K,)``
    (UV units, metres for the planar UVs of a world-unit scene), ``amplitudes
    (K,)``, ``steepness (K,)`` in [0, 1] (0 a sine wave, 1 sharp crests),
    ``phases (K,)``, and ``time`` (s). Wave ``i`` has ``k = 2 pi / L``,
    ``omega = sqrt(g k)`` (deep water) and phase ``theta = k D.x - omega t +
    phi``; the surface's normal (Tessendorf 2001, GPU Gems 1 ch. 1) is
    ``(-sum D_x k A cos theta, -sum D_y k A cos theta, 1 - sum Q k A sin theta)``.
    """

    directions: Array
    wavelengths: Array
    amplitudes: Array
    steepness: Array
    phases: Array
    time: Array

    @property
    def channels(self) -> int:
        """3: a normal."""
        return 3


def gerstner_waves(directions, wavelengths, amplitudes, steepness=None, phases=None, time=0.0) -> GerstnerWaves:
    """A validated :class:`GerstnerWaves` (directions normalised; ``steepness`` 0.5 and ``phases`` 0 by default)."""
    d = np.asarray(directions, np.float64).reshape(-1, 2)
    k = len(d)
    norm = np.linalg.norm(d, axis=1)
    if k == 0 or np.any(~np.isfinite(norm)) or np.any(norm == 0):
        raise SceneError("waves: directions must be non-zero finite 2-vectors, one per wave")
    lam = np.broadcast_to(np.asarray(wavelengths, np.float64), (k,))
    amp = np.broadcast_to(np.asarray(amplitudes, np.float64), (k,))
    q = np.broadcast_to(np.asarray(0.5 if steepness is None else steepness, np.float64), (k,))
    ph = np.broadcast_to(np.asarray(0.0 if phases is None else phases, np.float64), (k,))
    if np.any(~(lam > 0)) or np.any(~np.isfinite(lam)):
        raise SceneError("waves: wavelengths must be positive and finite")
    if np.any(~(amp >= 0)) or np.any(~np.isfinite(amp)):
        raise SceneError("waves: amplitudes must be non-negative and finite")
    if np.any(~((q >= 0) & (q <= 1))):
        raise SceneError("waves: steepness must be in [0, 1]")
    f32 = lambda a: jnp.asarray(np.asarray(a, np.float32))  # noqa: E731
    return GerstnerWaves(f32(d / norm[:, None]), f32(lam), f32(amp), f32(q), f32(ph), jnp.float32(time))


def wave_normal(waves: GerstnerWaves, u: Array, v: Array) -> tuple[Array, Array, Array]:
    """The tangent-space normal ``(a, b, c)`` (unnormalised) of ``waves`` at ``(u, v)`` ``(N,)``."""
    a = b = jnp.zeros_like(u)
    c = jnp.ones_like(u)
    for i in range(waves.wavelengths.shape[0]):  # K is static and small: unrolled
        k = 2 * jnp.pi / waves.wavelengths[i]
        omega = jnp.sqrt(GRAVITY * k)
        dx, dy = waves.directions[i, 0], waves.directions[i, 1]
        theta = k * (dx * u + dy * v) - omega * waves.time + waves.phases[i]
        ka = k * waves.amplitudes[i]
        cos_t, sin_t = jnp.cos(theta), jnp.sin(theta)
        a = a - dx * ka * cos_t
        b = b - dy * ka * cos_t
        c = c - waves.steepness[i] * ka * sin_t
    return a, b, c


def tangent_frame(scene, point: V3, normal: V3, prim: Array) -> tuple[V3, V3]:
    """Unit tangent ``T`` (along ``dp/du``) and bitangent ``B`` (along ``dp/dv``), both orthogonal to the
    outward unit ``normal``, ``B = +-(n x T)`` with the UV map's handedness."""
    n_tri = scene.triangles.count
    zero, one = jnp.zeros_like(point.x), jnp.ones_like(point.x)
    t_raw = V3(one, zero, zero)
    b_raw = V3(zero, -one, zero)
    if n_tri:
        tri = scene.triangles
        t = jnp.clip(prim, 0, n_tri - 1)
        if tri.uvs is not None:
            corner = [jnp.take(tri.faces[:, k], t) for k in range(3)]
            p = [V3(*(jnp.take(tri.points[:, a], c) for a in range(3))) for c in corner]
            uv = [[jnp.take(tri.uvs[:, k], c) for k in range(2)] for c in corner]
            e1, e2 = p[1] - p[0], p[2] - p[0]
            du1, dv1 = uv[1][0] - uv[0][0], uv[1][1] - uv[0][1]
            du2, dv2 = uv[2][0] - uv[0][0], uv[2][1] - uv[0][1]
            t_raw = e1 * dv2 - e2 * dv1  # dp/du times det (the sign of det fixes the handedness below)
            b_raw = e2 * du1 - e1 * du2
            det = du1 * dv2 - du2 * dv1
            sign = jnp.where(det < 0, -1.0, 1.0)
            t_raw, b_raw = t_raw * sign, b_raw * sign
        else:  # planar UVs (surface_uv): x-major (z, -y), y-major (x, z), z-major (x, -y)
            ax, ay, az = jnp.abs(normal.x), jnp.abs(normal.y), jnp.abs(normal.z)
            x_major = (ax >= ay) & (ax >= az)
            y_major = ~x_major & (ay >= az)
            t_raw = V3(jnp.where(x_major, 0.0, 1.0), zero, jnp.where(x_major, 1.0, 0.0))
            b_raw = V3(zero, jnp.where(y_major, 0.0, -1.0), jnp.where(y_major, 1.0, 0.0))
    if scene.has_spheres:
        sph = scene.spheres
        s = jnp.clip(prim - n_tri, 0, sph.count - 1)
        centre = V3(*(jnp.take(sph.center[:, a], s) for a in range(3)))
        w = point - centre
        is_sphere = prim >= n_tri
        t_raw = V3(*(jnp.where(is_sphere, a, b) for a, b in zip(V3(-w.z, zero, w.x), t_raw)))
        b_raw = V3(*(jnp.where(is_sphere, a, b) for a, b in zip(V3(zero, -one, zero), b_raw)))
    # Gram-Schmidt against the normal; a degenerate tangent (a pole) falls back to any perpendicular
    t_perp = t_raw - normal * dot(t_raw, normal)
    alt = V3(*(jnp.where(jnp.abs(normal.z) > 0.9, a, b) for a, b in zip(V3(one, zero, zero), V3(zero, zero, one))))
    alt = alt - normal * dot(alt, normal)
    good = dot(t_perp, t_perp) > 1e-12
    t_perp = V3(*(jnp.where(good, a, b) for a, b in zip(t_perp, alt)))
    tangent = t_perp * jax.lax.rsqrt(jnp.maximum(dot(t_perp, t_perp), 1e-30))
    cross = V3(normal.y * tangent.z - normal.z * tangent.y, normal.z * tangent.x - normal.x * tangent.z,
               normal.x * tangent.y - normal.y * tangent.x)
    bitangent = cross * jnp.where(dot(cross, b_raw) < 0, -1.0, 1.0)
    return tangent, bitangent


def bend_normal(d: V3, geometric: V3, shading: V3) -> V3:
    """The shading normal actually used: ``shading`` unless the view's mirror direction about it
    would go below the geometric surface, then bent so that it stays above.

    ``d`` the unit incoming direction, ``geometric`` and ``shading`` unit
    normals facing the incoming ray. The rule (after Keller et al. 2017, the
    Iray paper: "bend the shading normal such that the reflected view
    direction lies just above the surface"): with ``r = reflect(d, n_s)``,
    ``e = r . n_g`` and ``cos_o = -d . n_g``, if ``e < min(BEND_ELEVATION,
    cos_o) / 2``, ``r`` is replaced by the direction of ``r``'s tangential
    part raised to elevation ``BEND_ELEVATION`` (sine), and the normal by the
    half vector of the view and that direction. So the returned normal faces
    the viewer (``n . wo >= ~BEND_ELEVATION^2 / 2`` before rounding), its
    mirror direction stays above the surface (no reflection leaks into the
    surface, no grazing pixel turns black), and a flat normal map
    (``e = cos_o``) never fires the rule: ``shading`` is returned bit for bit.
    The fixed target elevation keeps the half vector well conditioned at
    grazing views (a target that shrank with ``cos_o`` would cancel in
    float32).
    """
    wo = -d
    cos_o = jnp.maximum(dot(wo, geometric), 0.0)
    r = d - shading * (2.0 * dot(d, shading))
    e = dot(r, geometric)
    bad = e < 0.5 * jnp.minimum(BEND_ELEVATION, cos_o)
    h = BEND_ELEVATION
    tang = r - geometric * e
    tang_wo = wo - geometric * cos_o  # fallback when r is along -n_g: the view's own tangential direction
    t2 = dot(tang, tang)
    use_wo = t2 < 1e-12
    tang = V3(*(jnp.where(use_wo, a, b) for a, b in zip(tang_wo, tang)))
    t2 = jnp.maximum(dot(tang, tang), 1e-30)
    r_new = tang * (jnp.sqrt(1.0 - h * h) * jax.lax.rsqrt(t2)) + geometric * h
    half = wo + r_new
    half = half * jax.lax.rsqrt(jnp.maximum(dot(half, half), 1e-30))
    return V3(*(jnp.where(bad, a, b) for a, b in zip(half, shading)))


def shading_normal(textures: Textures, scene, point: V3, normal: V3, facing: V3, d: V3, prim, material, uv) -> V3:
    """The bent (:func:`bend_normal`) normal-mapped shading normal facing the ray, or ``facing`` where
    no normal map is bound. ``normal`` is the outward geometric normal, ``facing`` the same turned to the ray."""
    tangent, bitangent = tangent_frame(scene, point, normal, prim)
    flip = jnp.where(dot(facing, normal) < 0, -1.0, 1.0)  # seen from behind: the bump is mirrored too
    out = facing
    for (row, name), tex in zip(textures.bindings, textures.maps):
        if name != NORMAL:
            continue
        if isinstance(tex, GerstnerWaves):
            a, b, c = wave_normal(tex, *uv)
        else:
            a, b, c = (2.0 * x - 1.0 for x in evaluate(tex, *uv))  # [0, 1] data -> [-1, 1]
        c = jnp.maximum(c, 1e-3)  # a tangent-space normal points out of the surface
        n_s = tangent * a + bitangent * b + normal * c
        n_s = n_s * (flip * jax.lax.rsqrt(dot(n_s, n_s)))
        # an unperturbed texel, (0, 0, c), is the geometric normal itself, bit for bit (no renormalising)
        level = (a == 0) & (b == 0)
        n_s = V3(*(jnp.where(level, f, x) for f, x in zip(facing, n_s)))
        bent = bend_normal(d, facing, n_s)
        on = material == row
        out = V3(*(jnp.where(on, x, y) for x, y in zip(bent, out)))
    return out


def has_normal_maps(scene) -> bool:
    """Whether the scene binds any normal map (static)."""
    return scene.textures is not None and any(name == NORMAL for _, name in scene.textures.bindings)


def refraction_below(refraction, facing: V3):
    """``refraction`` (:class:`jaxrt.optics.Refraction` about a shading normal) with a transmitted direction that
    would leave on the viewer's side of the geometric surface (``facing``, toward the viewer), or along it,
    lowered to elevation ``-BEND_ELEVATION`` below it (a flat normal map never triggers this: its
    transmitted rays are below already); total internal reflection keeps its mirror direction (above,
    by :func:`bend_normal`)."""
    t = refraction.direction
    e = dot(t, facing)
    h = BEND_ELEVATION
    tang = t - facing * e
    t2 = dot(tang, tang)
    lowered = tang * (jnp.sqrt(1.0 - h * h) * jax.lax.rsqrt(jnp.maximum(t2, 1e-30))) - facing * h
    lowered = V3(*(jnp.where(t2 > 1e-12, a, -b) for a, b in zip(lowered, facing)))
    fix = ~refraction.tir & (e >= 0)
    return refraction._replace(direction=V3(*(jnp.where(fix, a, b) for a, b in zip(lowered, t))))
