"""Ordinary RGB-coloured objects approached and left behind: the classic Doppler colour shift.

A row of five glowing panels, each 1 unit wide and 1.4 tall, 0.3 apart, on the line y = 10,
z = 0 in front of the camera (which sits at the origin looking along +Y, +Z up, 38 mm on a
36 mm sensor): red, green, blue and yellow plain RGB emission, and an orange / sky-blue checker
(Blender's Checker texture).  None of them has a temperature, so Starbow renders them in its
*default basis* (Planck at the camera's Default Temperature, 6504 K): their Doppler colour is
what the RGB model (``FrameSettings(rgb_model='tint' | 'spectral')``, ``--rgb-model``) makes of
them.  The view transform is Standard, so the hues on screen are the rendered ones.

``starbow demo`` renders the row with the camera moving toward it (approaching, β along +Y)
and away from it (receding, β along −Y) at a few speeds, with Effects = Doppler (aberration and
colour, no searchlight, so the brightness stays comparable), under both models.  Ahead
D = γ (1 ∓ β) = √((1 ∓ β)/(1 ± β)) (approaching / receding): 0.90, 0.82, 0.73 and 0.50 at
β = 0.1, 0.2, 0.3 and 0.6 approaching, 1.11 and 1.36 at 0.1 and 0.3 receding.  With the
spectral model each colour is read as a reflectance spectrum lit by 6504 K and shifted (what
left at λ arrives at λ D), and the visible band spans less than a factor 2, so small speeds
suffice.  On screen (the numpy model, ``addon/core/rgb_model.py``, display hues) the red panel
turns orange at β = 0.1 approaching (hue 3° → 42°) and yellow at 0.2 (60°), the green one cyan
(192°) then blue (246°), the yellow one green then blue; receding at 0.1 green turns orange
(42°) and blue cyan-blue (206°).  Further out the visible band sees reflectance outside the
fitted 360–830 nm, where every RGB model guesses (receding at 0.3 the red panel's fit rises
again in the ultraviolet and it turns blue).  With the tint model only
the illuminant shifts (c' = c ⊙ X(D)/X(1)): each panel keeps its hue and turns bluer-white or
redder.  The row also shrinks (approaching) or swells
(receding) by aberration: ahead the sky is magnified by D.

Build it with::

    .venv/bin/starbow python sample_scenes/colour_shift.py --output out/colour_shift.blend
    .venv/bin/starbow render out/colour_shift.blend --output out/cs.png --effects doppler \\
        --velocity 0 0.2 0 --rgb-model spectral
"""

import os
import sys

import bpy

if (_HERE := os.path.dirname(os.path.abspath(__file__))) not in sys.path:
    sys.path.insert(0, _HERE)  # for scene_kit, also when imported as a package module (demo)
import scene_kit  # noqa: E402

DISTANCE = 10.0  # the row is at y = DISTANCE
WIDTH, HEIGHT, GAP = 1.0, 1.4, 0.3
LENS = 38.0  # mm on a 36 mm sensor: the row fills 65 % of the width at rest, 91 % receding at 0.3
#: The panels left to right: name -> linear Rec. 709 emission colour, or two for a checker.
PANELS = (
    ("Red", (0.80, 0.04, 0.03)),
    ("Green", (0.05, 0.55, 0.06)),
    ("Blue", (0.04, 0.07, 0.75)),
    ("Yellow", (0.80, 0.60, 0.03)),
    ("Checker", ((0.85, 0.30, 0.04), (0.06, 0.40, 0.75))),
)
CHECKER_SCALE = 4.0  # checker cells across the panel's UV square
STRENGTH = 1.0
DEFAULT_TEMPERATURE = 6504.0  # the default basis: the RGB model's illuminant


def panel_centres():
    """name -> (x, y, z) of each panel's centre, left to right."""
    n = len(PANELS)
    span = n * WIDTH + (n - 1) * GAP
    return {name: (-span / 2 + WIDTH / 2 + i * (WIDTH + GAP), DISTANCE, 0.0)
            for i, (name, _) in enumerate(PANELS)}


def checker_material(name, colour1, colour2, strength=STRENGTH, scale=CHECKER_SCALE):
    """Emission(Checker(UV; ``colour1``, ``colour2``)): an RGB-textured emitter."""
    mat = scene_kit.emission_material(name, rgb=colour1, strength=strength)
    nt = mat.node_tree
    tc = nt.nodes.new("ShaderNodeTexCoord")
    ck = nt.nodes.new("ShaderNodeTexChecker")
    ck.inputs["Scale"].default_value = scale
    ck.inputs["Color1"].default_value = (*colour1, 1.0)
    ck.inputs["Color2"].default_value = (*colour2, 1.0)
    nt.links.new(tc.outputs["UV"], ck.inputs["Vector"])
    nt.links.new(ck.outputs["Color"], nt.nodes["Emission"].inputs["Color"])
    return mat


def _panel(name, centre, mat):
    """A WIDTH × HEIGHT quad at ``centre`` facing −Y (the camera), UVs over the unit square."""
    x, y, z = centre
    w, h = WIDTH / 2, HEIGHT / 2
    verts = [(x - w, y, z - h), (x + w, y, z - h), (x + w, y, z + h), (x - w, y, z + h)]
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(verts, [], [(0, 1, 2, 3)])
    uv = mesh.uv_layers.new(name="UVMap")
    for loop, co in zip(uv.data, ((0, 0), (1, 0), (1, 1), (0, 1))):
        loop.uv = co
    mesh.update()
    ob = bpy.data.objects.new(name, mesh)
    ob.data.materials.append(mat)
    bpy.context.scene.collection.objects.link(ob)
    return ob


def build(path=None, *, resolution=(320, 96), samples=16, beta=0.2, lens=LENS):
    """Build the colour-shift scene in a fresh file; save it to ``path`` when given.

    ``beta``: the camera's own velocity (toward the row, +Y; the demo sets each tile's).
    """
    scene = scene_kit.fresh_scene("Colour shift", resolution=resolution, samples=samples,
                                  view_transform="Standard", world="Black")
    for (name, colour), centre in zip(PANELS, panel_centres().values()):
        if isinstance(colour[0], tuple):
            mat = checker_material(f"{name} RGB", *colour)
        else:
            mat = scene_kit.emission_material(f"{name} RGB", rgb=colour, strength=STRENGTH)
        _panel(name, centre, mat)
    cam = scene_kit.add_camera(lens=lens, sensor_width=36.0, clip=(0.05, 200.0))
    if hasattr(cam, "starbow"):
        cam.starbow.velocity_mode = "WORLD"
        cam.starbow.velocity = (0.0, beta, 0.0)
        cam.starbow.default_temperature = DEFAULT_TEMPERATURE
    scene_kit.save(path)
    return scene


def main(argv=None):
    p = scene_kit.scene_parser(__doc__, resolution=(320, 96), samples=16)
    p.add_argument("--beta", type=float, default=0.2, help="camera speed toward the row (+Y)")
    a = p.parse_args(argv)
    build(a.output, resolution=tuple(a.resolution), samples=a.samples, beta=a.beta)
    print(f"saved {a.output}")


if __name__ == "__main__":
    main(sys.argv[1:])
