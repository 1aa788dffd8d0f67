"""A copy of a Cycles scene whose renders take their full sample count.  argv: SRC DST.

Adaptive sampling and the time limit off, so that at a high ``--samples`` even a tiny cube face
renders for minutes: for the tests and the benchmark of a signal landing inside a render
(``tests/test_interrupt.py``, ``benchmarks/bench_interrupt.py``).
"""

import sys

import bpy

bpy.ops.wm.open_mainfile(filepath=sys.argv[1])
scene = bpy.context.scene
scene.cycles.use_adaptive_sampling = False
scene.cycles.time_limit = 0
bpy.ops.wm.save_as_mainfile(filepath=sys.argv[2])
