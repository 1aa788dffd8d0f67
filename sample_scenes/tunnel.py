"""The seed's test scene: a tunnel emitting blackbody light at 3 500 K, 5 900 K and 10 000 K.

The camera sits at the tunnel's mouth looking down its axis (+Y) and moves toward the far end at
β = 0.6 (``cam.starbow.velocity = (0, 0.6, 0)``).  The walls are a checkerboard of 5 900 K tiles,
crossed by rings that alternate between 3 500 K and 10 000 K; the far end is a 10 000 K grid.
Every emitter is pure emission, so a few samples give a clean image.

Build it with::

    .venv/bin/starbow python sample_scenes/tunnel.py --output sample_scenes/tunnel.blend

or ``import tunnel; tunnel.build(path)`` from a script running with the add-on enabled.
"""

import os
import sys

import bpy

if (_HERE := os.path.dirname(os.path.abspath(__file__))) not in sys.path:
    sys.path.insert(0, _HERE)  # for scene_kit, also when imported as a package module (demo)
import scene_kit  # noqa: E402

LENGTH = 40.0  # tunnel length along +Y
HALF = 2.0  # half-width of the square cross-section
TILE = 1.0  # checker tile size


def mesh_object(name, quads, material):
    """One mesh object from a list of quads (each 4 vertices, counter-clockwise seen from inside)."""
    verts, faces = [], []
    for q in quads:
        base = len(verts)
        verts.extend(q)
        faces.append((base, base + 1, base + 2, base + 3))
    me = bpy.data.meshes.new(name)
    me.from_pydata(verts, [], faces)
    me.update()
    obj = bpy.data.objects.new(name, me)
    obj.data.materials.append(material)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def wall_quad(side, s0, s1, y0, y1, inset=0.0):
    """A quad on one of the four walls spanning wall coordinate s0..s1 and depth y0..y1."""
    a = HALF - inset
    if side == 0:  # floor z = -a, s along x
        return [(s0, y0, -a), (s1, y0, -a), (s1, y1, -a), (s0, y1, -a)]
    if side == 1:  # ceiling z = +a
        return [(s0, y0, a), (s0, y1, a), (s1, y1, a), (s1, y0, a)]
    if side == 2:  # left wall x = -a, s along z
        return [(-a, y0, s0), (-a, y1, s0), (-a, y1, s1), (-a, y0, s1)]
    return [(a, y0, s0), (a, y0, s1), (a, y1, s1), (a, y1, s0)]  # right wall x = +a


def build(path=None, *, resolution=(480, 270), samples=8, beta=0.6):
    """Build the tunnel scene in a fresh file; save it to ``path`` when given."""
    scene = scene_kit.fresh_scene("Tunnel", resolution=resolution, samples=samples,
                                  view_transform="AgX", world="Black")

    tiles, rings_warm, rings_hot = [], [], []
    n_s = int(2 * HALF / TILE)
    n_y = int(LENGTH / TILE)
    for side in range(4):
        for i in range(n_s):
            for k in range(n_y):
                if (i + k + side) % 2 == 0:
                    s0 = -HALF + i * TILE
                    tiles.append(wall_quad(side, s0, s0 + TILE, k * TILE, (k + 1) * TILE))
    for k in range(1, int(LENGTH / 4)):
        y = 4.0 * k
        for side in range(4):
            q = wall_quad(side, -HALF, HALF, y - 0.15, y + 0.15, inset=0.01)
            (rings_warm if k % 2 else rings_hot).append(q)
    end = []
    for i in range(4):
        for j in range(4):
            if (i + j) % 2 == 0:
                x0, z0 = -HALF + i * TILE, -HALF + j * TILE
                end.append([(x0, LENGTH, z0), (x0 + TILE, LENGTH, z0),
                            (x0 + TILE, LENGTH, z0 + TILE), (x0, LENGTH, z0 + TILE)])

    emission = scene_kit.emission_material
    mesh_object("Tiles 5900K", tiles, emission("Blackbody 5900K", 5900.0, strength=0.3))
    mesh_object("Rings 3500K", rings_warm, emission("Blackbody 3500K", 3500.0, strength=1.5))
    mesh_object("Rings 10000K", rings_hot + end,
                emission("Blackbody 10000K", 10000.0, strength=1.0))

    cam = scene_kit.add_camera(location=(0.0, 0.5, 0.0), lens=16.0, clip=(0.05, 200.0))
    if hasattr(cam, "starbow"):
        cam.starbow.velocity_mode = "WORLD"
        cam.starbow.velocity = (0.0, beta, 0.0)
        cam.starbow.default_temperature = 5900.0
    scene_kit.save(path)
    return scene


def main(argv=None):
    a = scene_kit.scene_parser(__doc__).parse_args(argv)
    build(a.output, resolution=tuple(a.resolution), samples=a.samples)
    print(f"saved {a.output}")


if __name__ == "__main__":
    main(sys.argv[1:])
