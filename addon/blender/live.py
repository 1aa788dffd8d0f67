# SPDX-License-Identifier: GPL-3.0-or-later
"""The live engine: Live preview (``cam.starbow.live``) and Preview Range, a relativistic
compositor preview that follows the camera (their operators, ``starbow.live_preview`` and
``starbow.live_preview_range``, are :mod:`..ui.op_live`: timers over :class:`LiveSession` and
:class:`RangeJob`).

With Live on, whenever the frame changes or the camera moves, the radiance map is captured
again from the camera's new position, at the preview's face size (``live_face_size``, 0:
matched to the preview's width) and sample count (``live_samples``, default 4), and the
viewport compositor shows it through the Set-up lens (the same lens group, LUT, effects and
drivers as Set Up Relativistic Compositor and the final render: only the map's resolution and
samples differ; switching the camera's *RGB Colour* rebuilds it from the same map).  The
capture runs one cube face per timer tick
(:func:`.capture.capture_steps`; between ticks the scene is exactly the user's), the
newest request wins (a request the camera or frame has left is dropped unfinished), and the
status bar shows ``Starbow Live: frame 12, face 3/6``.

Every finished map is written atomically next to the set-up maps
(``//starbow_cache/<blend>/live_<scene>_<frame>_<key>.exr``) and kept in an in-memory index
keyed by scene, camera, frame, observer position (to 1e-6), face size, samples, engine and
default temperature, plus an edit counter that any change to the scene other than the camera's
transform and Starbow's own data-blocks advances (a ``depsgraph_update_post`` handler).  A
frame already seen therefore shows at once (the compositor's map image is re-pointed and
reloaded); Preview Range fills the index for the scene's frame range in the background
(timer, progress, Esc keeps what is done), and playback then runs from the cached maps at the
speed of the compositor alone (no capture starts while the animation plays).  The index lives
for the Blender session: the live files are not reused by a later session (their content
depends on the scene, which the index's edit counter only tracks while it runs).

What Live changes is recorded in one :class:`.scene_state.Changes` stack and undone
when it is turned off: the Starbow compositor it built (the scene's previous compositor group
and precision come back, as with Remove Relativistic Compositor), or, when Set Up had built one,
its map image re-pointed back at the set-up map; ``use_compositing``; the viewports whose
compositor it switched on; in Camera Motion mode, the ``motion_velocity`` keys it made.  The
capture itself restores the render settings and output path after every face
(:class:`.capture.CaptureSession`): Live never writes into them.  Saving with Live
on saves the scene without Live's changes (``save_pre`` undoes them, ``save_post`` shows the
preview again), so the file opens cleanly without Starbow; handlers are not saved, ``live``
is only a property (with Starbow, opening such a file starts Live again).
"""

from __future__ import annotations

import hashlib
import math
import os

import bpy
from bpy.app.handlers import persistent
from bpy_extras import anim_utils

from ..core.errors import StarbowError, first_line, os_reason
from ..core.files import map_file_name
from ..core.radiance_map import FORMAT_VERSION, STARBOW_VERSION, RadianceMap
from ..core.settings import FrameSettings
from . import cache, camera_bridge, capture, compat, moving, props, scene_state
from .compositor_setup import (PART_TAG, TAG, bake_motion_velocity, build_compositor,
                               remove_compositor, write_map)
from .frame import auto_face_size, capture_defaults, check_scene_engine
from .progress import Progress, in_ui
from .quiet import quiet_blender

#: Observer positions are keyed to this many decimals (scene units).
POSITION_DIGITS = 6
#: Bounds of the automatic preview face size.
PREVIEW_FACE_MIN, PREVIEW_FACE_MAX = 16, 1024
MAP_NODE = "Starbow Map"
FACES = 6
#: Marks the map images Live loads, one per frame it shows (the value: the scene's name).
FRAME_IMAGE_TAG = "starbow_live_frame"
#: Bytes of decoded preview maps a session keeps loaded: frames shown again (playback of a
#: filled Preview Range) switch the map node to their image instead of decoding the file again.
FRAME_IMAGE_BUDGET = 768 << 20

#: key -> (map file, basis pass names): every map Live or Preview Range made this session.
_INDEX = {}
#: scene name -> LiveSession.
_SESSIONS = {}
#: Captures under way make and undo scene changes that are no edits: the depsgraph handler
#: ignores updates while ``busy`` > 0.  ``edits`` is the edit counter in every key.
_STATE = {"busy": 0, "edits": 0, "range": None}


def live_map_file(scene, frame, digest):
    """Where a live map is kept: next to the set-up maps, its own prefix (Set Up's pruning of
    ``compositor_*`` files leaves a filled preview range alone)."""
    return os.path.join(cache.cache_dir_for(scene),
                        map_file_name("live", frame, digest, scene_name=scene.name))


def cached_map(key):
    """``(path, names)`` of the map of ``key`` when it is indexed and still on disk, else None."""
    hit = _INDEX.get(key)
    if hit is not None and not os.path.isfile(hit[0]):
        del _INDEX[key]
        return None
    return hit


def clear_index():
    """Forget every indexed map (the files stay)."""
    _INDEX.clear()


class Want:
    """The map the preview needs: the scene at ``frame`` seen from ``observer`` with the
    preview's capture settings; ``key`` is its index key."""

    def __init__(self, scene, cam, frame, observer, face_size, samples, engine, default_t,
                 movers=()):
        self.frame, self.observer = int(frame), tuple(observer)
        self.face_size, self.samples, self.engine = int(face_size), int(samples), engine
        self.default_t = float(default_t)
        # the objects that move (their β changes what the map holds; :mod:`.moving`)
        moved = tuple((m.name, tuple(round(b, 9) for b in m.beta)) for m in movers)
        self.key = (scene.name, cam.name, self.frame,
                    tuple(round(float(x), POSITION_DIGITS) for x in observer),
                    self.face_size, self.samples, engine, self.default_t, _STATE["edits"],
                    *((moved,) if moved else ()))
        # the file name: the key, and what makes an older Starbow's file of it another map
        self.digest = hashlib.sha256(repr((self.key, STARBOW_VERSION, FORMAT_VERSION))
                                     .encode()).hexdigest()

    def describe(self):
        return f"{self.face_size}-px faces, {self.samples} sample(s)"


def preview_width(scene, context=None):
    """The preview's width in pixels: the widest 3D viewport (in the interface), at most the
    render width; the render width in background mode."""
    w = camera_bridge.render_size(scene)[0]
    best = 0
    wm = getattr(context, "window_manager", None) if context is not None else None
    for win in getattr(wm, "windows", []) if wm is not None else []:
        for area in win.screen.areas:
            if area.type == "VIEW_3D":
                best = max([best] + [r.width for r in area.regions if r.type == "WINDOW"])
    return min(w, best) if best else w


def preview_face_size(scene, cam, width):
    """``live_face_size``, else the full capture's automatic face size (at rest) scaled to a
    preview ``width`` pixels wide, rounded down to a power of two, in [16, 1024]."""
    s = cam.starbow
    if s.live_face_size > 0:
        return int(s.live_face_size)
    model = camera_bridge.camera_model(scene, cam)
    n = auto_face_size(model, (0.0, 0.0, 0.0)) * width / max(1, model.width)
    n = 2 ** math.floor(math.log2(max(1.0, n)))
    return int(min(PREVIEW_FACE_MAX, max(PREVIEW_FACE_MIN, n)))


def want_at(scene, frame=None, width=None):
    """The :class:`Want` of ``frame`` (default: the current one; another frame is visited and
    left again)."""
    cam = camera_bridge.camera_object(scene)
    camera_bridge.camera_model(scene, cam)  # unsupported cameras fail here, in one line
    check_scene_engine(scene)
    cur = scene.frame_current, scene.frame_subframe
    frame = cur[0] if frame is None else int(frame)
    _STATE["busy"] += 1
    try:
        movers, _ = moving.moving_objects(scene, scene_state.pick_view_layer(scene), frame)
        observer = tuple(scene.camera.matrix_world.translation)
    finally:
        if (scene.frame_current, scene.frame_subframe) != cur:
            scene.frame_set(cur[0], subframe=cur[1])
        _STATE["busy"] -= 1
    default_t, _ = capture_defaults(cam, FrameSettings())
    n = preview_face_size(scene, cam, width or camera_bridge.render_size(scene)[0])
    return Want(scene, cam, frame, observer, n, cam.starbow.live_samples, scene.render.engine,
                default_t, movers)


def _flush():
    vl = getattr(bpy.context, "view_layer", None)
    if vl is not None:
        vl.update()


class Request:
    """One capture under way: a :func:`.capture.capture_steps` generator, one face per
    :meth:`step`."""

    def __init__(self, scene, want):
        self.scene, self.want, self.faces = scene, want, 0
        self.steps = capture.capture_steps(
            scene, frame=want.frame, face_size=want.face_size, engine=want.engine,
            samples=want.samples, default_temperature=want.default_t)

    def step(self):
        """Render the next face; returns ``(path, names, rmap)`` once the map is written,
        else None."""
        _STATE["busy"] += 1
        try:
            with quiet_blender():
                try:
                    self.faces = next(self.steps)
                    return None
                except StopIteration as stop:
                    rmap = stop.value
                finally:
                    # Evaluate the capture's own (undone) changes now, while the depsgraph
                    # handler ignores them: they are no edits of the scene.
                    _flush()
        except capture.ObserverMoved:
            raise
        except ValueError as e:
            raise StarbowError(str(e)) from None
        except RuntimeError as e:
            raise StarbowError(f"the preview capture failed: {e}") from None
        finally:
            _STATE["busy"] -= 1
        self.faces = FACES
        want = self.want
        rmap.info["cache"] = {"hit": False, "path": None, "key": want.digest}
        path = live_map_file(self.scene, want.frame, want.digest)
        try:
            write_map(rmap, path)
        except OSError as e:
            raise StarbowError(f"cannot write the preview map {path} ({os_reason(e)})") from None
        names = tuple(shown_passes(rmap))
        _INDEX[want.key] = (path, names)
        return path, names, rmap

    def drop(self):
        self.steps.close()


def _tree(scene):
    tree = compat.compositor_group(scene)
    return tree if tree is not None and TAG in tree else None


def _map_image(tree):
    node = tree.nodes.get(MAP_NODE)
    return node, (getattr(node, "image", None) if node is not None else None)


def shown_passes(rmap):
    """The passes of ``rmap`` the lens reads: the bases, and the driven-temperature and
    moving-object passes (ln D_e and the bases' moving parts) where the map has them.

    A frame's map is shown by switching the map node's image only when its linked passes are
    these (:meth:`LiveSession.show`); otherwise the compositor is built again."""
    extra = (["Varying", "VaryingLogT"] if rmap.varying is not None else []) + (
        ["MotionLogD", *rmap.moving_names()] if rmap.log_doppler is not None else [])
    return rmap.names() + extra


def _linked_passes(node):
    return {o.name for o in node.outputs if o.is_linked}


def _same_file(img, path):
    return os.path.normcase(os.path.abspath(bpy.path.abspath(img.filepath))) == \
        os.path.normcase(os.path.abspath(path))


def _blend_path(path):
    if bpy.data.filepath:
        try:
            return bpy.path.relpath(path)
        except ValueError:  # another drive (Windows)
            pass
    return path


class FrameImages:
    """The preview maps a session has shown, each a loaded image (newest last), within
    :data:`FRAME_IMAGE_BUDGET`: showing a frame again points the map node at its image, with
    no file read (a Blender image decodes its file on first use; a 1024 × 512 map takes
    longer to decode than to composite at 640 × 360).  Found by name and checked by
    :data:`FRAME_IMAGE_TAG`, never through kept references."""

    def __init__(self, scene_name):
        self.scene_name = scene_name
        self.images = {}  # map path → (image name, bytes)
        self.original = None  # (tree, image): the tree's own map image, while Live's shows

    def remember(self, tree, img):
        """Note ``tree``'s own map image ``img`` before the map node shows Live's."""
        if img.get(FRAME_IMAGE_TAG) is None:
            self.original = (tree.name, img.name)

    def put_back(self):
        """Give the map node its tree's own image back (so that removing the tree removes
        it, and set-up's shows its map again)."""
        if self.original is None:
            return
        tree_name, image_name = self.original
        self.original = None
        tree = bpy.data.node_groups.get(tree_name)
        img = bpy.data.images.get(image_name)
        node = tree.nodes.get(MAP_NODE) if tree is not None else None
        if node is not None and img is not None:
            node.image = img

    def _alive(self, name):
        img = bpy.data.images.get(name)
        return img if img is not None and img.get(FRAME_IMAGE_TAG) == self.scene_name else None

    def get(self, path, like, nbytes):
        """The loaded image of the map file ``path`` (colour settings as ``like``'s; about
        ``nbytes`` once decoded)."""
        entry = self.images.pop(path, None)
        img = self._alive(entry[0]) if entry else None
        if img is None:
            img = bpy.data.images.load(path, check_existing=False)
            img.name = f"Starbow Live Map ({self.scene_name})"
            img[FRAME_IMAGE_TAG] = self.scene_name
            try:
                img.colorspace_settings.name = like.colorspace_settings.name
            except TypeError:  # pragma: no cover - a configuration without that space
                pass
            img.filepath = _blend_path(path)
            entry = (img.name, int(nbytes))
        self.images[path] = (img.name, entry[1])
        self._trim()
        return img

    def _trim(self):
        total = sum(b for _, b in self.images.values())
        for path in list(self.images)[:-1]:  # never the newest (shown now)
            if total <= FRAME_IMAGE_BUDGET:
                break
            name, b = self.images.pop(path)
            img = self._alive(name)
            if img is not None and img.users == 0:
                bpy.data.images.remove(img)
            total -= b

    def clear(self):
        """Remove every image (the map node shows another one by then)."""
        for name, _ in self.images.values():
            img = self._alive(name)
            if img is not None:
                bpy.data.images.remove(img)
        self.images = {}


def _motion_curves(cam):
    ad = cam.animation_data
    if ad is None or ad.action is None or ad.action_slot is None:
        return []
    bag = anim_utils.action_get_channelbag_for_slot(ad.action, ad.action_slot)
    if bag is None:
        return []
    return [fc for fc in (bag.fcurves.find("starbow.motion_velocity", index=i)
                          for i in range(3)) if fc is not None]


class LiveSession:
    """Live preview of one scene: :meth:`tick` does one unit of work (show a cached map, or
    render one face of the newest request); :meth:`stop` restores the scene.

    The operator calls :meth:`tick` from its timer; tests call it directly (background mode
    has no timers).
    """

    def __init__(self, scene, cam, context=None):
        self.scene, self.cam = scene, cam
        self.changes = scene_state.Changes()
        self.prepared = False
        self.request = None
        self.shown = None  # the key of the map the compositor shows
        self.status = ""
        self.dropped = 0
        self.captures = 0
        self.width = preview_width(scene, context)
        self.ui = context is not None and in_ui(context)
        self._context = context
        self.operator = None  # the modal operator running the ticks (the interface)
        self.frames = FrameImages(scene.name)

    # -- what Live changes ------------------------------------------------------------------
    def _prepare(self):
        """Record (and make) the changes that outlive one tick; once per session."""
        if self.prepared:
            return
        scene, ch = self.scene, self.changes
        groups = set(bpy.data.node_groups)
        # Last undone: the lens group's sub-groups that removing the tree leaves unused.
        ch.push(lambda: [bpy.data.node_groups.remove(g) for g in list(bpy.data.node_groups)
                         if g not in groups and g.users == 0])
        old = scene.render.use_compositing
        ch.push(lambda: setattr(scene.render, "use_compositing", old))
        ch.push(self.frames.clear)  # last: the map node shows set-up's image again first
        tree = _tree(scene)
        if tree is not None:
            node, img = _map_image(tree)
            setup = dict(path=bpy.path.abspath(tree.get("starbow_map", "")),
                         image=img.name if img is not None else None,
                         frame=tree.get("starbow_frame"), camera=tree.get("starbow_camera"))
            ch.push(lambda: self._restore_setup(setup))
        else:
            ch.push(lambda: _tree(scene) is not None and remove_compositor(scene))
        if self.ui:
            wm = self._context.window_manager
            for win in wm.windows:
                for area in win.screen.areas:
                    for space in area.spaces if area.type == "VIEW_3D" else ():
                        if space.type == "VIEW_3D" and space.shading.use_compositor == "DISABLED":
                            ch.set(space.shading, "use_compositor", "CAMERA")
        cam = self.cam
        if cam.starbow.velocity_mode == "MOTION" and not _motion_curves(cam):
            self._bake_motion(cam)
        ch.push(self.frames.put_back)  # first undone: the tree's own map image on its node
        self.prepared = True

    def _bake_motion(self, cam):
        scene = self.scene
        had_ad = cam.animation_data is not None
        had_action = had_ad and cam.animation_data.action is not None
        old = tuple(cam.starbow.motion_velocity)
        _STATE["busy"] += 1
        try:
            bake_motion_velocity(scene, cam, range(scene.frame_start, scene.frame_end + 1))
        finally:
            _STATE["busy"] -= 1

        def undo():
            ad = cam.animation_data
            if ad is not None and not had_action and ad.action is not None:
                action = ad.action
                ad.action = None
                if action.users == 0:
                    bpy.data.actions.remove(action)
            else:
                bag = anim_utils.action_get_channelbag_for_slot(ad.action, ad.action_slot)
                for fc in _motion_curves(cam):
                    bag.fcurves.remove(fc)
            if not had_ad:
                cam.animation_data_clear()
            cam.starbow.motion_velocity = old

        self.changes.push(undo)

    def _restore_setup(self, setup):
        """Give back the map the set-up compositor showed before Live."""
        scene = self.scene
        tree = _tree(scene)
        if tree is not None and tree.get("starbow_live") is None:
            node, img = _map_image(tree)
            original = bpy.data.images.get(setup["image"] or "")
            if node is not None and original is not None and img != original:
                node.image = original
            tree["starbow_map"] = setup["path"]
            if setup["frame"] is not None:
                tree["starbow_frame"] = setup["frame"]
            if "starbow_preview" in tree:
                del tree["starbow_preview"]
            return
        # Live had to build a tree of its own (other bases, camera): set-up's again.
        cam = bpy.data.objects.get(setup["camera"] or "") or self.cam
        if setup["path"] and os.path.isfile(setup["path"]):
            build_compositor(scene, cam, RadianceMap.load(setup["path"]), setup["path"])
        else:
            remove_compositor(scene)

    def show(self, want, path, names, rmap=None):
        """Make the compositor read the map at ``path``."""
        self._prepare()
        scene, cam = self.scene, camera_bridge.camera_object(self.scene)
        tree = _tree(scene)
        _STATE["busy"] += 1
        try:
            node, img = (_map_image(tree) if tree is not None else (None, None))
            if img is not None and tree.get("starbow_camera") == cam.name \
                    and _linked_passes(node) == set(names) \
                    and tree.get("starbow_rgb_model") == cam.starbow.rgb_model:
                if not _same_file(img, path):
                    self.frames.remember(tree, img)
                    n = want.face_size  # a full capture's map: 4n × 2n, RGBA float passes
                    node.image = self.frames.get(path, img, 8 * n * n * 16 * (len(names) + 1))
                    if _linked_passes(node) != set(names):  # pragma: no cover - other passes
                        raise StarbowError(f"the preview map {path} lost its passes")
            else:
                # 1: Live built the first Starbow tree; 2: it replaced set-up's.
                mark = 1 if tree is None else tree.get("starbow_live", 2)
                self.frames.put_back()  # the old tree goes with its own image
                tree = build_compositor(scene, cam, rmap or RadianceMap.load(path), path)
                tree["starbow_live"] = mark
            tree["starbow_map"] = path
            tree["starbow_frame"] = want.frame
            tree["starbow_preview"] = want.describe()
            _flush()
        finally:
            _STATE["busy"] -= 1
        self.shown = want.key

    # -- one tick ---------------------------------------------------------------------------
    def _drop(self):
        if self.request is not None:
            self.request.drop()
            self.request = None
            self.dropped += 1

    def playing(self):
        screen = getattr(bpy.context, "screen", None)
        return bool(getattr(screen, "is_animation_playing", False))

    def tick(self):
        """One unit of work; returns what it did: ``'cached'`` (a map from the index shown or
        already showing), ``'face'`` (a face rendered), ``'done'`` (a map finished and
        shown), ``'restarted'`` (the camera moved mid-capture), ``'waiting'`` (playback or a
        Preview Range runs: no capture now).

        Raises
        ------
        StarbowError
            No camera, an engine or camera Starbow cannot use, a failed render.
        """
        want = want_at(self.scene, width=self.width)
        hit = cached_map(want.key)
        if hit is not None:
            self._drop()
            if self.shown != want.key or self.rgb_stale():
                self.show(want, *hit)
            self.status = f"Starbow Live: frame {want.frame} (cached preview map, " \
                          f"{want.describe()})"
            return "cached"
        if self.playing() or _STATE["range"] is not None:
            self.status = f"Starbow Live: frame {want.frame} not captured yet"
            return "waiting"
        if self.request is not None and self.request.want.key != want.key:
            self._drop()  # the newest request wins
        if self.request is None:
            self.request = Request(self.scene, want)
        try:
            done = self.request.step()
        except capture.ObserverMoved:
            self._drop()
            return "restarted"
        if done is None:
            self.status = (f"Starbow Live: frame {want.frame}, face {self.request.faces}/"
                           f"{FACES} ({want.describe()})")
            return "face"
        self.request = None
        self.captures += 1
        self.show(want, *done)
        self.status = f"Starbow Live: frame {want.frame} ({want.describe()}; the final render " \
                      "uses the full settings)"
        return "done"

    def show_cached(self):
        """Show the current frame's map if it is indexed (frame changes, playback)."""
        try:
            want = want_at(self.scene, width=self.width)
        except StarbowError:
            return False
        hit = cached_map(want.key)
        if hit is None:
            return False
        if self.shown != want.key or self.rgb_stale():
            self.show(want, *hit)
        return True

    def rgb_stale(self):
        """Whether the compositor shows another RGB model than the camera's (it was switched
        while Live runs): the next tick rebuilds it from the same map, with no capture."""
        tree = _tree(self.scene)
        s = getattr(self.scene.camera, "starbow", None)
        return (tree is not None and s is not None
                and tree.get("starbow_rgb_model") != s.rgb_model)

    def suspend(self):
        """Undo what Live changed (kept running: :meth:`tick` or :meth:`show_cached` shows the
        preview again)."""
        self._drop()
        self.prepared = False
        self.shown = None
        try:
            self.changes.restore()
        finally:
            self.changes = scene_state.Changes()

    def stop(self):
        """Drop the capture under way and restore everything Live changed."""
        _SESSIONS.pop(self.scene.name, None)
        self.suspend()


def session_for(scene):
    """The running :class:`LiveSession` of ``scene``, or None."""
    s = _SESSIONS.get(scene.name)
    if s is not None:
        try:
            s.scene.name
        except ReferenceError:
            _SESSIONS.pop(scene.name, None)
            return None
    return s


def start(scene, cam, context=None):
    """Start Live on ``scene`` (the interface: the modal operator runs its ticks)."""
    s = session_for(scene)
    if s is None:
        s = _SESSIONS[scene.name] = LiveSession(scene, cam, context)
    if context is not None and in_ui(context) and not getattr(s, "operator", None):
        bpy.ops.starbow.live_preview("INVOKE_DEFAULT")
    return s


def stop(scene):
    s = session_for(scene)
    if s is not None:
        s.stop()


def _on_live_changed(cam, context):
    scene = getattr(context, "scene", None) or bpy.context.scene
    if scene is None:
        return
    if cam.starbow.live:
        if scene.camera != cam:
            return  # Live follows the scene camera; this camera is not it
        start(scene, cam, context)
    else:
        s = session_for(scene)
        if s is not None and s.cam == cam:
            try:
                s.stop()
            except RuntimeError as e:  # some settings could not be restored
                print(f"Starbow Live: {first_line(e)}")


# --------------------------------------------------------------------------------------------
# Preview Range
# --------------------------------------------------------------------------------------------

class RangeJob:
    """Fill the index for ``frames``: one face per :meth:`step`; :meth:`handle` is the modal
    handler (Esc cancels and keeps the maps done)."""

    def __init__(self, scene, frames, context=None):
        self.scene, self.frames = scene, list(frames)
        if not self.frames:
            raise StarbowError("the scene's frame range is empty")
        self.width = preview_width(scene, context)
        want_at(scene, width=self.width)  # bad cameras and engines fail before the first face
        self.index, self.request = 0, None
        self.made, self.reused = [], []
        self.progress = Progress(context or bpy.context, len(self.frames))
        self.finished = False
        _STATE["range"] = self

    @property
    def done(self):
        return self.index >= len(self.frames)

    def step(self):
        """One face of the next frame not cached (or skip a cached one)."""
        if self.done:
            return
        f = self.frames[self.index]
        if self.request is None:
            want = want_at(self.scene, f, width=self.width)
            if cached_map(want.key) is not None:
                self.reused.append(f)
                self._next(f"frame {f}: cached")
                return
            self.request = Request(self.scene, want)
        try:
            done = self.request.step()
        except capture.ObserverMoved:  # the camera was edited: capture the frame again
            self.request.drop()
            self.request = None
            return
        self.progress(self.request.faces / FACES if done is None else 1.0,
                      f"frame {f}: face {self.request.faces}/{FACES}")
        if done is not None:
            self.request = None
            self.made.append(f)
            self._next(f"frame {f}: preview map ready")

    def _next(self, message):
        self.index += 1
        self.progress.step_done(message)
        if self.done:
            self.finish()

    def status(self):
        if self.done:
            return None
        faces = self.request.faces if self.request is not None else 0
        return (f"Starbow Preview Range: frame {self.frames[self.index]} "
                f"({self.index + 1}/{len(self.frames)}), face {faces}/{FACES}, Esc cancels")

    def finish(self):
        if self.finished:
            return
        self.finished = True
        if self.request is not None:
            self.request.drop()
            self.request = None
        self.progress.end()
        if _STATE["range"] is self:
            _STATE["range"] = None
        s = session_for(self.scene)
        if s is not None:
            s.show_cached()

    def handle(self, context, event):
        """The modal handler: Esc cancels (the maps done stay indexed), timer events step."""
        if event.type == "ESC" and event.value == "PRESS":
            self.finish()
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        self.step()
        return {"FINISHED"} if self.done else {"RUNNING_MODAL"}


def session_named(scene_name):
    """The :class:`LiveSession` started for the scene named ``scene_name``, or None (its scene
    is not checked: :func:`session_for`)."""
    return _SESSIONS.get(scene_name)


def range_running():
    """Whether a :class:`RangeJob` is filling the index."""
    return _STATE["range"] is not None


# --------------------------------------------------------------------------------------------
# Handlers
# --------------------------------------------------------------------------------------------

_SKIP_IMAGE_TYPES = {"RENDER_RESULT", "COMPOSITING"}


def _is_edit(update):
    idb = update.id
    if isinstance(idb, bpy.types.Object) and idb.type == "CAMERA":
        return False  # its position is in the key; its lens only changes how the map is read
    if isinstance(idb, (bpy.types.Camera, bpy.types.Action)):
        return False
    if isinstance(idb, bpy.types.Image) and (idb.type in _SKIP_IMAGE_TYPES or PART_TAG in idb):
        return False
    if isinstance(idb, bpy.types.NodeTree) and (TAG in idb or PART_TAG in idb):
        return False
    if isinstance(idb, bpy.types.Scene):
        return update.is_updated_shading or update.is_updated_geometry
    return update.is_updated_geometry or update.is_updated_shading or \
        update.is_updated_transform


@persistent
def _on_depsgraph(scene, depsgraph):
    if _STATE["busy"] or not _SESSIONS:
        return
    if any(_is_edit(u) for u in depsgraph.updates):
        _STATE["edits"] += 1


@persistent
def _on_frame_change(scene, *args):
    if _STATE["busy"]:
        return
    s = _SESSIONS.get(scene.name)
    if s is not None and s.scene == scene:
        s.show_cached()


@persistent
def _on_save_pre(*args):
    for s in list(_SESSIONS.values()):
        try:
            s.suspend()
        except (RuntimeError, ReferenceError):
            pass


@persistent
def _on_save_post(*args):
    for s in list(_SESSIONS.values()):
        try:
            s.show_cached()
        except (RuntimeError, ReferenceError, StarbowError):
            pass


@persistent
def _on_load_pre(*args):
    _SESSIONS.clear()  # the old file's data goes away: nothing to restore
    _STATE["range"] = None
    clear_index()


def _restart():
    wm = bpy.context.window_manager
    for win in getattr(wm, "windows", []):
        scene = win.scene
        cam = scene.camera
        if cam is not None and getattr(cam, "starbow", None) is not None and cam.starbow.live:
            with bpy.context.temp_override(window=win, scene=scene):
                start(scene, cam, bpy.context)
    return None


@persistent
def _on_load_post(*args):
    if bpy.app.background:
        return
    bpy.app.timers.register(_restart, first_interval=0.2)


HANDLERS = (("depsgraph_update_post", _on_depsgraph), ("frame_change_post", _on_frame_change),
            ("save_pre", _on_save_pre), ("save_post", _on_save_post),
            ("load_pre", _on_load_pre), ("load_post", _on_load_post))


def add_handlers():
    """Install the handlers (file loads, saves, frame changes, edits) and the Live toggle's
    listener (:data:`.props.LIVE_LISTENERS`); what ``register()`` calls."""
    for name, fn in HANDLERS:
        lst = getattr(bpy.app.handlers, name)
        if fn not in lst:
            lst.append(fn)
    if _on_live_changed not in props.LIVE_LISTENERS:
        props.LIVE_LISTENERS.append(_on_live_changed)


def remove_handlers():
    """Remove what :func:`add_handlers` installed and stop every session (the scenes come
    back as they were); what ``unregister()`` calls."""
    if _on_live_changed in props.LIVE_LISTENERS:
        props.LIVE_LISTENERS.remove(_on_live_changed)
    for name, fn in HANDLERS:
        lst = getattr(bpy.app.handlers, name)
        if fn in lst:
            lst.remove(fn)
    for s in list(_SESSIONS.values()):
        try:
            s.stop()
        except (RuntimeError, ReferenceError):
            pass
    _SESSIONS.clear()
