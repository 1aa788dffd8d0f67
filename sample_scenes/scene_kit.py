"""Shared pieces of the scene scripts: a fresh scene, emission materials, math nodes, a camera.

Used by the sample scenes in this folder, by ``benchmarks/speed_accuracy.py`` and by the scenes
the tests build (``tests/helpers/``, ``tests/test_capture.py``, ``tests/test_direct.py``).  It
imports ``bpy``, so it runs inside Blender or next to the ``bpy`` module; it is not part of the
extension (``sample_scenes/`` is left out of the extension's zip).

The scripts in this folder find it on ``sys.path`` (``starbow python sample_scenes/X.py`` puts
the folder there; each script also adds it itself, for when it is imported as
``starbow.sample_scenes.<name>``, as ``starbow demo`` does); the tests and the benchmark add
the folder themselves.
"""

import argparse
import math

import bpy

#: ``rotation_euler`` of a camera looking along +Y with +Z up (+X to the right).
LOOK_ALONG_Y = (math.pi / 2, 0.0, 0.0)

#: Vector Math operations whose result is the scalar ``Value`` output, not ``Vector``.
_SCALAR_VECTOR_OPS = frozenset({"DOT_PRODUCT", "DISTANCE", "LENGTH"})


def fresh_scene(name=None, *, engine="CYCLES", resolution=None, samples=None, denoise=False,
                adaptive_sampling=None, filter_width=None, view_transform=None, world=None,
                world_strength=0.0, factory_settings=False):
    """Start from an empty file and set up its scene for rendering.

    Parameters
    ----------
    name : str, optional
        The scene's name (left as Blender's ``"Scene"`` when not given).
    engine : str
        ``scene.render.engine``.  For ``"CYCLES"`` the device is the CPU and denoising is
        ``denoise``.
    resolution : (int, int), optional
        Width and height in pixels, at 100 %; Blender's default when not given.
    samples : int, optional
        Cycles' samples per pixel, or Eevee's render samples for an Eevee engine.
    denoise : bool
        Cycles' denoising.
    adaptive_sampling : bool, optional
        Cycles' adaptive sampling; Blender's default (on) when not given.
    filter_width : float, optional
        Cycles' pixel filter width in pixels (0.01: every pixel is its centre ray).
    view_transform : str, optional
        ``scene.view_settings.view_transform`` (``"Standard"``, ``"AgX"`` …).
    world : str, optional
        Make an empty World of this name, Background strength ``world_strength``, the scene's
        world.  None: the scene has no world.
    world_strength : float
        The Background strength of ``world`` (0: a black world).
    factory_settings : bool
        Start from Blender's factory settings (``read_factory_settings``: the tests, which must
        not depend on a user's startup file or preferences) instead of the home file
        (``read_homefile``, which keeps the add-ons enabled, so ``cam.starbow`` exists).

    Returns
    -------
    bpy.types.Scene
        The new file's scene.
    """
    if factory_settings:
        bpy.ops.wm.read_factory_settings(use_empty=True)
    else:
        bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    if name is not None:
        scene.name = name
    scene.render.engine = engine
    if engine == "CYCLES":
        cy = scene.cycles
        cy.device = "CPU"
        cy.use_denoising = denoise
        if samples is not None:
            cy.samples = samples
        if adaptive_sampling is not None:
            cy.use_adaptive_sampling = adaptive_sampling
        if filter_width is not None:
            cy.filter_width = filter_width
    elif engine.startswith("BLENDER_EEVEE") and samples is not None:
        scene.eevee.taa_render_samples = samples
    if resolution is not None:
        scene.render.resolution_x, scene.render.resolution_y = resolution
        scene.render.resolution_percentage = 100
    if view_transform is not None:
        scene.view_settings.view_transform = view_transform
    if world is not None:
        w = bpy.data.worlds.new(world)
        w.node_tree.nodes["Background"].inputs["Strength"].default_value = world_strength
        scene.world = w
    return scene


def emission_material(name, temperature=None, *, rgb=None, strength=1.0):
    """A pure-emission material: Emission(Blackbody(``temperature``)) or Emission(``rgb``).

    Its node tree holds only the nodes named ``"Material Output"``, ``"Emission"`` and, for a
    temperature, ``"Blackbody"`` (Blender's default names), so a caller can add a pattern.

    Parameters
    ----------
    name : str
        The material's name.
    temperature : float, optional
        Kelvin, for a Blackbody colour.
    rgb : (float, float, float), optional
        A linear RGB colour instead of ``temperature``.
    strength : float
        The Emission node's strength.

    Returns
    -------
    bpy.types.Material
    """
    if (temperature is None) == (rgb is None):
        raise ValueError(f"material {name!r}: give a temperature or an rgb colour (one of them)")
    mat = bpy.data.materials.new(name)  # Blender 5: node-based from the start
    nt = mat.node_tree
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    em = nt.nodes.new("ShaderNodeEmission")
    em.inputs["Strength"].default_value = strength
    if temperature is not None:
        bb = nt.nodes.new("ShaderNodeBlackbody")
        bb.inputs["Temperature"].default_value = temperature
        nt.links.new(bb.outputs["Color"], em.inputs["Color"])
    else:
        em.inputs["Color"].default_value = (*rgb, 1.0)
    nt.links.new(em.outputs["Emission"], out.inputs["Surface"])
    return mat


def math_node(nt, operation, *inputs, vector=False):
    """A Math (or Vector Math) node computing ``operation`` of ``inputs``, in node tree ``nt``.

    Parameters
    ----------
    nt : bpy.types.NodeTree
    operation : str
        The node's ``operation`` (``"MULTIPLY"``, ``"MULTIPLY_ADD"``, ``"SINE"`` …).
    *inputs : bpy.types.NodeSocket or float or sequence or None
        The node's inputs in order: a socket is linked, a value is set as the input's default,
        None leaves the input as it is.
    vector : bool
        A Vector Math node instead of a Math node.

    Returns
    -------
    bpy.types.NodeSocket
        The node's result (``Value`` for the scalar Vector Math operations).
    """
    node = nt.nodes.new("ShaderNodeVectorMath" if vector else "ShaderNodeMath")
    node.operation = operation
    for socket, value in zip(node.inputs, inputs):
        if isinstance(value, bpy.types.NodeSocket):
            nt.links.new(value, socket)
        elif value is not None:
            socket.default_value = value
    if vector and operation in _SCALAR_VECTOR_OPS:
        return node.outputs["Value"]
    return node.outputs[0]


def add_camera(name="Camera", *, location=(0.0, 0.0, 0.0), rotation=LOOK_ALONG_Y, lens=None,
               sensor_width=None, clip=None, scene=None):
    """A camera object (and its data, both called ``name``), made the scene's camera.

    Parameters
    ----------
    name : str
    location : (float, float, float)
    rotation : (float, float, float)
        ``rotation_euler`` (XYZ, radians); the default looks along +Y with +Z up.
    lens : float, optional
        Focal length in mm; Blender's 50 mm when not given.
    sensor_width : float, optional
        Sensor width in mm; Blender's 36 mm when not given.
    clip : (float, float), optional
        Clip start and end; Blender's (0.1, 1000) when not given.
    scene : bpy.types.Scene, optional
        The scene (the context's by default).

    Returns
    -------
    bpy.types.Object
    """
    scene = scene or bpy.context.scene
    data = bpy.data.cameras.new(name)
    if lens is not None:
        data.lens = lens
    if sensor_width is not None:
        data.sensor_width = sensor_width
    if clip is not None:
        data.clip_start, data.clip_end = clip
    cam = bpy.data.objects.new(name, data)
    cam.location = location
    cam.rotation_euler = rotation
    scene.collection.objects.link(cam)
    scene.camera = cam
    return cam


def save(path):
    """Save the open file to ``path`` (compressed); nothing when ``path`` is None or empty."""
    if path:
        bpy.ops.wm.save_as_mainfile(filepath=str(path), compress=True)


def scene_parser(doc, *, resolution=(480, 270), samples=8,
                 resolution_help="width and height in pixels"):
    """The command line every scene script shares: ``--output``, ``--resolution``, ``--samples``.

    Parameters
    ----------
    doc : str
        The script's docstring (its first line is the description).
    resolution : (int, int)
        The default ``--resolution``.
    samples : int
        The default ``--samples``.
    resolution_help : str
        The help text of ``--resolution``.

    Returns
    -------
    argparse.ArgumentParser
        Add the script's own options to it.
    """
    p = argparse.ArgumentParser(description=doc.splitlines()[0])
    p.add_argument("--output", required=True, help="where to save the .blend")
    p.add_argument("--resolution", nargs=2, type=int, default=resolution,
                   metavar=("W", "H"), help=resolution_help)
    p.add_argument("--samples", type=int, default=samples, help="Cycles samples per pixel")
    return p
