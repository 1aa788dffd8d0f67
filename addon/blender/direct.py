# SPDX-License-Identifier: GPL-3.0-or-later
"""The direct method (``--method direct``): Cycles traces the rest-frame rays themselves.

Instead of capturing a radiance map and resampling it (the texture method of the cubemap
path), a custom OSL camera (Cycles, Blender ≥ 5.0) maps every pixel to the moving observer's
viewing direction ``d_obs`` (the scene camera's own projection: perspective with its focal
length, sensor fit, shift and pixel aspect, or a 360° equirectangular panorama; the pure
:class:`~..core.camera.CameraModel`) and traces the ray that light really arrives along in the
scene's rest frame, ``d_rest = obs_to_rest(d_obs, β)`` (:func:`~..core.optics.aberrate`), from
the camera's position.  Nothing is resampled, so this is the accuracy reference of the texture
method, and the output is sharp wherever the aberration squeezes the sky (forward).

One frame:

1. a temporary camera at the scene camera's world position and rotation (scale dropped), its
   clip range copied, type ``CUSTOM`` with :data:`SHADER_SOURCE` as an internal text block,
   compiled; the shader's parameters (:func:`camera_parameters`) are set from the frame's
   camera model and β (world frame, turned into the OSL camera space);
2. one Cycles render at the output resolution with one light group per Planck basis, exactly as
   the capture makes its channels (:mod:`.capture`: the same scene analysis, light-group
   set-up, pass reading and closure ``Σ c_j = combined``), everything restored afterwards;
3. the compositor group "Starbow Doppler" (:mod:`starbow.node_groups.doppler`) applies the
   Doppler–searchlight LUT per pixel with D computed from that pixel's own observer-frame ray,
   plus exposure and the effects switch, and the file is written atomically
   (:func:`.pipeline.write_composite`).

Requirements and limits
-----------------------
* **Cycles on the CPU.**  The custom camera is evaluated by OSL, which Cycles runs on the CPU
  (and, in its kernel source, on OptiX; on CUDA, HIP, oneAPI and Metal it reads an all-zero
  throughput and skips every ray: a black image).  Starbow therefore renders the direct method
  with ``scene.cycles.device = 'CPU'`` (restored afterwards).  OSL *shading*
  (``scene.cycles.shading_system``) is not needed: camera shaders are independent of it.
  Eevee and other engines are refused.
* In the PyPI ``bpy`` module, Cycles' ``oslquery`` module is not on ``sys.path``; without it the
  shader silently fails to compile and the render is black.  :func:`ensure_oslquery` adds
  Blender's own ``site-packages`` and a failed compile is a :class:`StarbowError`, never a
  black image.
* The OSL camera clips at ``clip_start`` along the ray (a sphere), Blender's perspective camera
  at the plane ``z = -clip_start``: they differ only for objects closer than the clip distance.
* No depth of field (the observer is a pinhole), no camera motion blur (β is the frame's),
  no stereo.  The OSL arithmetic is float32: ray directions agree with the float64 optics to
  ~2e-7 (perspective, |β| = 0.9) and ~1e-5 at |β| = 0.99, where the aberration magnifies
  rounding by up to γ(1 + |β|) (``tests/test_direct.py``).
* D is evaluated at the pixel centre while the rendered pixel is a filtered average of rays
  around it (see :mod:`starbow.node_groups.doppler`).
"""

from __future__ import annotations

import re
import time

import bpy
import numpy as np

from ...node_groups import doppler
from ...node_groups import images as node_images
from ..core import optics
from ..core.errors import StarbowError
from ..core.settings import FrameResult, check_engine
from . import capture, compat, scene_analysis, scene_state
from .compositor import (Compositor, feed_log_doppler, feed_moving_parts, feed_rgb_table,
                         feed_varying, rgb_basis)
from . import frame
from .frame import black_frame_warning
from .quiet import captured_output, quiet_blender

__all__ = [
    "SHADER_NAME",
    "SHADER_SOURCE",
    "SHADER_PARAMETERS",
    "PROJECTION_CODES",
    "ensure_oslquery",
    "camera_parameters",
    "compile_camera",
    "set_camera_parameters",
    "render_passes",
    "render",
]

SHADER_NAME = "starbow_camera.osl"

#: ``CameraModel.projection`` → the shader's ``projection`` parameter.
PROJECTION_CODES = {"PERSP": 0, "EQUIRECT": 1}

#: The aberrating camera.  OSL camera space: +X right, +Y up, +Z forward (Blender's camera looks
#: along its −Z); the raster position is (0, 0) at the bottom-left corner of the image and (1, 1)
#: at the top-right.  The aberration is :func:`optics.aberrate`'s cancellation-free form.
SHADER_SOURCE = r"""/* Starbow: the aberrating camera of the direct method (a Cycles OSL camera).
 *
 * For the raster position r (0..1 from the bottom-left), the moving observer's viewing
 * direction d_obs in camera space (+X right, +Y up, +Z forward):
 *   perspective:      d_obs ~ (plane_left + r.x plane_width, plane_bottom + r.y plane_height, 1)
 *   equirectangular:  az = 2 pi (r.x - 1/2), lat = pi (r.y - 1/2),
 *                     d_obs = (cos lat sin az, sin lat, cos lat cos az)
 * and the ray traced is the rest-frame direction (beta: observer velocity over c, camera space)
 *   d_rest ~ d_perp / gamma + (mu - |beta|) u,   u = beta / |beta|,  mu = d_obs . u,
 * with 1 - mu = |d_obs - u|^2 / 2 and 1 / gamma = sqrt((1 - |beta|)(1 + |beta|)).
 */

shader starbow_camera(
    int projection = 0
        [[ string label = "Projection (0 perspective, 1 equirectangular)" ]],
    float plane_left = -0.36
        [[ string label = "Image plane left (x at z = 1)" ]],
    float plane_bottom = -0.24
        [[ string label = "Image plane bottom (y at z = 1)" ]],
    float plane_width = 0.72
        [[ string label = "Image plane width" ]],
    float plane_height = 0.48
        [[ string label = "Image plane height" ]],
    vector beta = vector(0.0, 0.0, 0.0)
        [[ string label = "Velocity over c (camera space)" ]],
    output point position = point(0.0, 0.0, 0.0),
    output vector direction = vector(0.0, 0.0, 1.0),
    output color throughput = color(1.0))
{
  point r = camera_shader_raster_position();
  vector d;
  if (projection == 1) {
    float az = (r[0] - 0.5) * M_2PI;
    float lat = (r[1] - 0.5) * M_PI;
    float cl = cos(lat);
    d = vector(cl * sin(az), sin(lat), cl * cos(az));
  }
  else {
    d = normalize(vector(plane_left + r[0] * plane_width, plane_bottom + r[1] * plane_height,
                         1.0));
  }
  float b = length(beta);
  if (b > 0.0) {
    vector u = beta / b;
    vector t = d - u;
    float omm = 0.5 * dot(t, t);
    float omb = 1.0 - b;
    float inv_gamma = sqrt(omb * (1.0 + b));
    float a = (omb - omm) - (1.0 - omm) * inv_gamma;
    d = normalize(d * inv_gamma + a * u);
  }
  position = point(0.0, 0.0, 0.0);
  direction = d;
  throughput = color(1.0);
}
"""

#: The parameters the compiled shader must expose in ``Camera.cycles_custom``.
SHADER_PARAMETERS = ("projection", "plane_left", "plane_bottom", "plane_width", "plane_height",
                     "beta")



# --------------------------------------------------------------------------------------------
# The OSL camera
# --------------------------------------------------------------------------------------------

def ensure_oslquery():
    """Make Cycles' ``oslquery`` module importable (the PyPI ``bpy`` lacks it on ``sys.path``).

    Raises
    ------
    StarbowError
        It cannot be found even in Blender's own ``site-packages``.
    """
    compat.add_blender_site_packages()
    try:
        import oslquery  # noqa: F401
    except ImportError:
        raise StarbowError(
            "--method direct needs Cycles' OSL support (the oslquery module), which this "
            "Blender build lacks; use --method cubemap") from None


def camera_parameters(camera, beta):
    """The OSL camera's parameters for a camera model and a world-frame velocity.

    Parameters
    ----------
    camera : CameraModel
        The observer's camera (projection, image plane, world rotation).
    beta : array_like
        Observer velocity over c in world coordinates, shape ``(3,)``.

    Returns
    -------
    dict
        ``projection`` (0 perspective, 1 equirectangular); ``plane_left``, ``plane_bottom``,
        ``plane_width``, ``plane_height``: the image plane at OSL ``z = 1`` spanned by raster
        0..1 (:meth:`CameraModel.plane_params` × the resolution, so that raster
        ``((px + ½)/W, (py + ½)/H)`` is exactly that model's pixel centre); ``beta``: the
        velocity in OSL camera space, ``(x, y, −z)`` of ``Rᵀ β`` with ``R`` the camera's
        world rotation.

    Raises
    ------
    ValueError
        Bad ``beta`` (:func:`optics.validate_beta`).
    """
    b = optics.validate_beta(beta)
    if b.shape != (3,):
        raise ValueError(f"beta must be one 3-vector, got shape {b.shape}")
    r = np.asarray(camera.rotation, dtype=np.float64)
    r = r / np.linalg.norm(r, axis=0)
    bc = r.T @ b
    params = {"projection": PROJECTION_CODES[camera.projection],
              "beta": (float(bc[0]), float(bc[1]), float(-bc[2]))}
    if camera.projection == "PERSP":
        sx, sy, ox, oy = camera.plane_params()
        params.update(plane_left=float(ox), plane_bottom=float(oy),
                      plane_width=float(sx * camera.width), plane_height=float(sy * camera.height))
    else:
        params.update(plane_left=-1.0, plane_bottom=-1.0, plane_width=2.0, plane_height=2.0)
    return params


def _first_error(text):
    """The first OSL compiler error of ``text``, without Blender's temporary file name."""
    for line in text.splitlines():
        if "error" in line.lower():
            line = re.sub(r"^\s*ERROR:\s*", "", line.strip())
            line = re.sub(r"^\S*\.osl:(\d+):", rf"{SHADER_NAME} line \1:", line)
            return line
    return None


def compile_camera(cam_data, source=None):
    """Make ``cam_data`` a custom OSL camera running ``source`` and compile it.

    Parameters
    ----------
    cam_data : bpy.types.Camera
    source : str, optional
        OSL source, default :data:`SHADER_SOURCE`.

    Returns
    -------
    bpy.types.Text
        The internal text block holding the shader (the caller removes it with the camera).

    Raises
    ------
    StarbowError
        ``oslquery`` is missing, the shader does not compile (with the compiler's first error),
        or its parameters did not appear in ``cam_data.cycles_custom``.
    """
    ensure_oslquery()
    from cycles import osl as cycles_osl  # Blender's bundled Cycles add-on

    source = SHADER_SOURCE if source is None else source
    text = bpy.data.texts.new(SHADER_NAME)
    text.from_string(source)
    reports = []
    try:
        with captured_output((1, 2)) as printed:
            cam_data.type = "CUSTOM"
            cam_data.custom_mode = "INTERNAL"
            cam_data.custom_shader = text  # Cycles compiles it here already (an RNA update)...
            # ... and once more, where we see the result.
            ok = cycles_osl.update_custom_camera_shader(
                cam_data, lambda kind, message: reports.append((set(kind), str(message))))
        if not ok or not cam_data.custom_bytecode:
            detail = _first_error(printed()) or next(
                (m for kind, m in reports if "ERROR" in kind), "no details")
            raise StarbowError(f"the Starbow OSL camera failed to compile ({detail}); "
                               "the direct method cannot render")
        missing = [p for p in SHADER_PARAMETERS if p not in cam_data.cycles_custom]
        if missing:
            raise StarbowError(f"the Starbow OSL camera compiled without its parameters "
                               f"{', '.join(missing)}; the direct method cannot render")
    except BaseException:
        cam_data.custom_shader = None
        bpy.data.texts.remove(text)
        raise
    return text


def set_camera_parameters(cam_data, params):
    """Write :func:`camera_parameters` into ``cam_data.cycles_custom`` (keyframeable there)."""
    props = cam_data.cycles_custom
    for key, value in params.items():
        if key not in props:
            raise KeyError(f"the custom camera has no parameter {key!r}")
        if isinstance(value, tuple):
            props[key] = [float(v) for v in value]
        elif isinstance(props[key], int):
            props[key] = int(value)
        else:
            props[key] = float(value)
    cam_data.update_tag()


# --------------------------------------------------------------------------------------------
# The render
# --------------------------------------------------------------------------------------------

def render_passes(ctx, settings, progress=None):
    """Render the per-basis channels along the rest-frame rays at the output's pixels.

    A :class:`.capture.CaptureSession` whose temporary camera is the aberrating OSL camera at
    the scene camera's position and rotation, rendered once at the output's resolution.

    Parameters
    ----------
    ctx : FrameContext
        The frame (:func:`.frame.frame_context`: the scene at that frame, its camera model
        and velocity).
    settings : FrameSettings
        Not used beyond the frame's context: ``ctx.engine`` and ``ctx.samples`` (the
        settings', else the camera's Starbow sample count, else the scene's).

    Returns
    -------
    dict
        ``temperatures`` (list, K), ``basis`` (list of ``(H, W, 3)`` float32, top row first,
        adding up to ``combined``), ``combined``, ``residual`` (relative size of what the
        closure redistributed), ``warnings``, ``timings`` (setup, compile, render, read, split).

    Raises
    ------
    StarbowError
        Not Cycles; the shader does not compile; the render failed.
    """
    scene = ctx.scene
    engine = check_engine(ctx.engine, method="direct", where=f"the engine {ctx.engine!r}")
    camera = ctx.camera
    w, h = camera.width, camera.height
    default_t, samples = ctx.default_temperature, ctx.samples
    vl = scene_state.pick_view_layer(scene, None)

    def configure(session):
        t0 = time.perf_counter()
        with quiet_blender():
            text = compile_camera(session.cam_data)
        cam_data = session.cam_data

        def remove_shader():  # unhook the camera first: it must never point at a freed text
            cam_data.custom_shader = None
            bpy.data.texts.remove(text)

        session.changes.push(remove_shader)
        session.timings["compile"] = time.perf_counter() - t0
        set_camera_parameters(session.cam_data, camera_parameters(camera, ctx.velocity.beta))
        # The custom camera runs in OSL on the CPU (other GPU back-ends render it black).
        session.changes.set(scene.cycles, "device", "CPU")
        return w, h

    t0 = time.perf_counter()
    try:
        session = capture.CaptureSession(scene, vl, engine, ctx.frame, samples, default_t,
                                         configure, t0, beta=ctx.velocity.beta)
    except (ValueError, RuntimeError) as e:
        raise StarbowError(str(e)) from None
    try:
        timings = session.timings
        timings["setup"] -= timings.get("compile", 0.0)
        temps = session.temps
        if progress:
            progress(0.05, f"frame {ctx.frame}: direct render ({w}×{h}, {len(temps)} "
                           f"basis channel{'s' if len(temps) != 1 else ''})")
        try:
            with quiet_blender():
                stack = session.render_view(camera.rotation, "direct")
        except RuntimeError as e:
            raise StarbowError(f"the direct render failed: {e}") from None
        except (ValueError, OSError) as e:
            raise StarbowError(f"cannot read the direct render's passes: {e}") from None
        combined, basis, residual = session.split(stack, keep_varying=True)
        temps = session.temps  # the varying emitters' bounced light may add a basis
    finally:
        try:
            session.close()
        except RuntimeError as e:
            raise StarbowError(str(e)) from None
    timings = {k: timings.get(k, 0.0) for k in ("setup", "compile", "render", "read", "split")}
    return dict(temperatures=temps, basis=basis, combined=combined.astype(np.float32),
                residual=residual, warnings=list(session.warnings), timings=timings,
                varying=session.varying_result, log_doppler=session.log_doppler_result,
                moving=session.moving_result or {})


def doppler_compositor(scene, temperatures, basis, lut, rgb=None, varying=None,
                       log_doppler=None, moving=None):
    """A temporary compositor running "Starbow Doppler" on the rendered channels ``basis``
    (with ``rgb``, a :class:`.frame.RGBChoice` of the spectral model: its table too; with
    ``varying = (colour, Y·lnT)``, light with a driven Blackbody temperature; with
    ``log_doppler``, the ln D_e of moving objects, :mod:`.moving`, and ``moving``, their
    part of each basis, ``{temperature: (H, W, 3)}``)."""
    names = [scene_analysis.basis_name(t) for t in temperatures]
    rgb_j = rgb_basis(rgb)
    comp = Compositor("Starbow Direct Frame", lambda: doppler.build_doppler_group(
        len(names), basis_names=names, cross_terms=list(lut.flagged.any(axis=1)),
        rgb_basis=rgb_j, varying=varying is not None, moving=log_doppler is not None,
        moving_bases=[list(temperatures).index(t) for t in (moving or {})]))
    try:
        for name, c in zip(names, basis):
            comp.feed_array(name, f"Starbow Direct {name}", c)
        if varying is not None:
            feed_varying(comp, varying, "Starbow Direct")
        if log_doppler is not None:
            feed_log_doppler(comp, log_doppler, "Starbow Direct")
            feed_moving_parts(comp, temperatures, names, moving or {}, "Starbow Direct")
        comp.feed("LUT", comp.own(node_images.new_lut_image(lut, "Starbow Direct LUT",
                                                            pack=False)))
        if rgb_j is not None:
            feed_rgb_table(comp, rgb.table, "Starbow Direct RGB Table")
    except BaseException:
        comp.remove()
        raise
    return comp


def render(ctx, output, settings, progress=None):
    """Render one frame with the direct method into ``output`` (``.png`` or ``.exr``).

    Called by :func:`.pipeline.render_frame` where the shot's plan says direct; the face size,
    capture and interpolation settings of the cubemap method do not apply.

    Returns
    -------
    FrameResult
        ``timings``: setup, compile, render, read, split, lut, composite, write (seconds).

    Raises
    ------
    StarbowError
        Not Cycles, the OSL camera does not compile, or a render failed; nothing is written
        then.
    """
    check_engine(ctx.engine, method="direct", where=f"the engine {ctx.engine!r}")
    if progress:
        progress(0.0, f"frame {ctx.frame}: direct (OSL camera)")
    passes = render_passes(ctx, settings, progress)
    t0 = time.perf_counter()
    lut = frame.build_lut(passes["temperatures"], passes.get("log_doppler"))
    rgb = frame.rgb_choice(ctx.rgb_model, passes["temperatures"], ctx.default_temperature)
    t1 = time.perf_counter()
    if progress:
        progress(0.9, f"frame {ctx.frame}: composite")
    comp = doppler_compositor(ctx.scene, passes["temperatures"], passes["basis"], lut, rgb,
                              passes.get("varying"), passes.get("log_doppler"),
                              passes.get("moving"))
    try:
        try:
            times = comp.render(ctx.scene, doppler.doppler_inputs(
                ctx.camera, ctx.velocity.beta, lut, ctx.effects, ctx.exposure,
                rgb_table=rgb.table, rgb_model=rgb.model), output, ctx.overlay)
        except ValueError as e:
            raise StarbowError(str(e)) from None
    finally:
        comp.remove()
    timings = {**passes["timings"], "lut": t1 - t0, **times}
    warnings = list(passes["warnings"])
    if rgb.warning:
        warnings.append(f"frame {ctx.frame}: {rgb.warning}")
    black = black_frame_warning(ctx, lut)
    if black:
        warnings.append(black)
    return FrameResult(ctx.frame, ctx.velocity.beta, ctx.velocity.gamma, ctx.velocity.limited,
                       output, timings, warnings, False)
