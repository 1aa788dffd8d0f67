"""Blender glue: everything here may import bpy."""
