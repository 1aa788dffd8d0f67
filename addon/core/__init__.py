"""Pure numpy physics, colour and geometry.  Never imports bpy."""
