"""Penrose–Terrell: identical glowing spheres seen by a camera flying past them at β = 0.9.

The camera sits at the origin looking along +Y (+Z up) and moves along +X (to the right of the
picture) at β = 0.9 (``cam.starbow.velocity = (0.9, 0, 0)``).  A row of spheres (radius 0.5) lies
on the line y = 3, z = 0, parallel to the motion.  Every sphere is a 10 000 K blackbody emitter
with a latitude/longitude grid (lines every 30°, emitting 40 % as much), and its grid's
pole points at the camera's path (−Y), the way a ball "faces" a passer-by.

The spheres sit where, at the design speed ``BETA = 0.9``, the moving camera sees their centres at
45°, 67.5°, 90°, 112.5° and 135° from the direction of motion, evenly across its 90° view; one
more (at 20°) is only seen at rest.  What to look at:

* every outline stays a circle (aberration is conformal: Penrose 1959, Terrell 1959), even though
  the spheres are magnified by D, from 0.83 up to 3.75 across the view;
* the sphere straight ahead (the "hero", ``HERO``) is, in the rest frame, 64° *behind* the
  camera's side line: its grid pole, turned toward the camera's path, appears turned away to the
  left: the apparent "Terrell rotation";
* identical 10 000 K spheres change colour across the view: D = γ (1 − β cos θ) runs from 0.83
  (bluer, brighter) at 45° to 3.75 (orange, ≈ 200 × dimmer) at 135°.

Build it with::

    .venv/bin/starbow python sample_scenes/penrose_terrell.py --output out/penrose_terrell.blend

or ``import penrose_terrell; penrose_terrell.build(path)`` from a script running with the add-on
enabled.
"""

import math
import os
import sys

import bpy

if (_HERE := os.path.dirname(os.path.abspath(__file__))) not in sys.path:
    sys.path.insert(0, _HERE)  # for scene_kit, also when imported as a package module (demo)
import scene_kit  # noqa: E402

BETA = 0.9  # the design speed: sphere positions are chosen for it
DISTANCE = 3.0  # the row of spheres is at y = DISTANCE
RADIUS = 0.5
TEMPERATURE = 10000.0
#: Where the moving camera (at BETA) sees each sphere's centre, degrees from the motion (+X).
OBSERVED_ANGLES = (20.0, 45.0, 67.5, 90.0, 112.5, 135.0)
HERO = "Sphere 90"  # the one straight ahead in the moving view


def rest_angle(theta_obs, beta=BETA):
    """The rest-frame angle (deg) to the motion of the light seen at ``theta_obs`` (deg).

    Aberration of viewing directions (docs/physics.md): cos θ_rest = (cos θ_obs − β)/(1 − β cos θ_obs).
    """
    c = math.cos(math.radians(theta_obs))
    return math.degrees(math.acos((c - beta) / (1.0 - beta * c)))


def sphere_positions(beta=BETA):
    """name -> (x, y, z): the sphere whose centre the moving camera sees at each observed angle."""
    out = {}
    for a in OBSERVED_ANGLES:
        t = math.radians(rest_angle(a, beta))
        out[f"Sphere {a:g}"] = (
            DISTANCE * math.cos(t) / math.sin(t), DISTANCE, 0.0)
    return out


def grid_material(name, temperature, strength, *, meridians=12, parallels=6, width=0.07,
                  line_level=0.4):
    """Emission(Blackbody(T) × grid): a latitude/longitude grid on the UV sphere.

    The grid only tints the colour by a grey factor (``line_level`` on the lines), so the emitter
    stays one Planck temperature (exact in Starbow's Doppler LUT) and never goes black: the
    silhouette stays closed for the circularity measurement.
    """
    mat = scene_kit.emission_material(name, temperature, strength=strength)
    nt = mat.node_tree
    coords = nt.nodes.new("ShaderNodeTexCoord")
    sep = nt.nodes.new("ShaderNodeSeparateXYZ")
    nt.links.new(coords.outputs["UV"], sep.inputs["Vector"])

    def math_node(op, *inputs):
        return scene_kit.math_node(nt, op, *inputs)

    def on_line(coord, count):
        # distance to the nearest grid line, in cells: |fract(u·n + ½) − ½| < width
        f = math_node("FRACT", math_node("ADD", math_node("MULTIPLY", coord, count), 0.5))
        return math_node("LESS_THAN", math_node("ABSOLUTE", math_node("SUBTRACT", f, 0.5)),
                         width)

    line = math_node("MAXIMUM", on_line(sep.outputs["X"], meridians),
                     on_line(sep.outputs["Y"], parallels))
    level = math_node("SUBTRACT", 1.0, math_node("MULTIPLY", line, 1.0 - line_level))
    mix = nt.nodes.new("ShaderNodeMix")
    mix.data_type = "RGBA"
    mix.blend_type = "MULTIPLY"
    mix.inputs["Factor"].default_value = 1.0
    # Blackbody → Mix → Emission (the last link replaces Blackbody → Emission)
    nt.links.new(nt.nodes["Blackbody"].outputs["Color"], mix.inputs["A"])
    nt.links.new(level, mix.inputs["B"])
    nt.links.new(mix.outputs["Result"], nt.nodes["Emission"].inputs["Color"])
    return mat


def build(path=None, *, resolution=(480, 270), samples=8, beta=BETA, lens=18.0,
          temperature=TEMPERATURE, strength=1.0):
    """Build the Penrose–Terrell scene in a fresh file; save it to ``path`` when given.

    ``beta`` is the camera's speed along +X (the spheres stay where they are for ``BETA``);
    ``lens`` the focal length in mm on a 36 mm sensor (18 mm: a 90° wide view; longer lenses
    zoom in on :data:`HERO`, which stays at the centre).
    """
    scene = scene_kit.fresh_scene("Penrose-Terrell", resolution=resolution, samples=samples,
                                  view_transform="AgX", world="Black")

    mat = grid_material(f"Blackbody {temperature:.0f}K grid", temperature, strength)
    for name, loc in sphere_positions().items():
        bpy.ops.mesh.primitive_uv_sphere_add(radius=RADIUS, location=loc, segments=64,
                                             ring_count=32)
        ob = bpy.context.object
        ob.name = ob.data.name = name
        ob.rotation_euler = (math.pi / 2, 0.0, 0.0)  # the grid's pole (+Z) toward −Y
        ob.data.materials.append(mat)
        bpy.ops.object.shade_smooth()

    # Looking along +Y, +Z up, +X to the right.
    cam = scene_kit.add_camera(lens=lens, sensor_width=36.0, clip=(0.05, 200.0))
    if hasattr(cam, "starbow"):
        cam.starbow.velocity_mode = "WORLD"
        cam.starbow.velocity = (beta, 0.0, 0.0)
        cam.starbow.default_temperature = temperature
    scene_kit.save(path)
    return scene


def main(argv=None):
    p = scene_kit.scene_parser(__doc__)
    p.add_argument("--beta", type=float, default=BETA, help="camera speed along +X")
    p.add_argument("--lens", type=float, default=18.0, help="focal length, mm (36 mm sensor)")
    a = p.parse_args(argv)
    build(a.output, resolution=tuple(a.resolution), samples=a.samples, beta=a.beta, lens=a.lens)
    print(f"saved {a.output}")


if __name__ == "__main__":
    main(sys.argv[1:])
