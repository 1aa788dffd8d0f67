"""quiet.py: Blender's stdout hidden on the command line, its stderr passed on, and with
``stderr=True`` the headless OpenGL start-up's EGL_BAD_MATCH lines dropped and nothing else.

Each case runs in a fresh Python process, so what reaches the real file descriptors 1 and 2 is
what a terminal would show.
"""

import os
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EGL = ("EGL Error (0x3009): EGL_BAD_MATCH: Arguments are inconsistent (for example, a valid "
       "context requires buffers not supplied by a valid surface).")


def run(body, verbose=False):
    """Run ``body`` (after ``quiet.enable()``) in a fresh process; its stdout and stderr."""
    code = textwrap.dedent("""
        import os, sys
        from starbow.addon.blender import quiet
        quiet.enable()
        EGL = {egl!r}
        def c_out(text):  # what Blender's C code prints: straight to the file descriptor
            os.write(1, text.encode())
        def c_err(text):
            os.write(2, text.encode())
    """).format(egl=EGL) + textwrap.dedent(body)
    env = dict(os.environ)
    env.pop("STARBOW_VERBOSE", None)
    if verbose:
        env["STARBOW_VERBOSE"] = "1"
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                       cwd=ROOT, timeout=60)
    return p


def test_gl_start_up_lines_are_dropped_and_everything_else_is_kept():
    p = run("""
        with quiet.quiet_blender(stderr=True):
            c_out("Fra:1 Mem:12M | Compositing\\n")
            c_err(EGL + "\\n" + EGL + "\\n")
            c_err("Error: a real problem\\n")
            c_err(EGL + "\\n")
        sys.stderr.write("starbow: after\\n")
    """)
    assert p.returncode == 0, p.stderr
    assert p.stdout == ""
    assert p.stderr == "Error: a real problem\nstarbow: after\n"


def test_only_the_exact_line_is_dropped():
    other = [EGL.replace("0x3009", "0x3001"), "EGL Error (0x3009): EGL_BAD_MATCH: something else",
             "note: " + EGL]
    p = run(f"""
        with quiet.quiet_blender(stderr=True):
            for line in {other!r}:
                c_err(line + "\\n")
    """)
    assert p.returncode == 0, p.stderr
    assert p.stderr.splitlines() == other


def test_on_failure_all_of_stderr_and_the_stdout_tail_are_shown():
    p = run("""
        try:
            with quiet.quiet_blender(stderr=True):
                c_out("Blender's last words\\n")
                c_err(EGL + "\\n")
                raise RuntimeError("boom")
        except RuntimeError:
            pass
    """)
    assert p.returncode == 0, p.stderr
    assert p.stdout == ""
    assert p.stderr == EGL + "\nBlender said:\nBlender's last words\n"


def test_without_stderr_true_stderr_passes_at_once():
    p = run("""
        with quiet.quiet_blender():
            c_out("Fra:1\\n")
            c_err(EGL + "\\n")
            sys.stderr.write("starbow: inside\\n")
            sys.stderr.flush()
    """)
    assert p.returncode == 0, p.stderr
    assert p.stdout == ""
    assert p.stderr == EGL + "\nstarbow: inside\n"


def test_nested_blocks_hold_stderr_once():
    p = run("""
        with quiet.quiet_blender():
            with quiet.quiet_blender(stderr=True):
                with quiet.quiet_blender(stderr=True):
                    c_err(EGL + "\\n" + "kept\\n")
            c_out("hidden\\n")
    """)
    assert p.returncode == 0, p.stderr
    assert (p.stdout, p.stderr) == ("", "kept\n")


def test_starbow_verbose_hides_nothing():
    p = run("""
        with quiet.quiet_blender(stderr=True):
            c_out("Fra:1\\n")
            c_err(EGL + "\\n")
    """, verbose=True)
    assert p.returncode == 0, p.stderr
    assert (p.stdout, p.stderr) == ("Fra:1\n", EGL + "\n")


def test_the_docstring_example_runs(bpy):
    import doctest

    from starbow.addon.blender import quiet  # Blender glue: imports bpy (the fixture's)

    result = doctest.testmod(quiet, report=False)
    assert (result.attempted, result.failed) == (1, 0)
