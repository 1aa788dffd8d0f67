# SPDX-License-Identifier: GPL-3.0-or-later
"""A digest of a .blend file's content: the same for the same Blender state, whatever bytes
Blender left to chance while writing it.

The radiance-map cache keys an open file by a snapshot of its state
(:func:`..blender.cache.scene_state_fingerprint`), so two snapshots of one state must hash
alike.  Their bytes need not be alike:

* **Pointer identifiers.**  Blender 5 writes a stable identifier in place of each address, but
  a temporary copy freed while one data-block is written can leave its address to data of the
  next one, which then gets the earlier identifier (Blender's own writer says so).  Which data
  meets which freed address depends on the heap, i.e. on everything that ran before: measured,
  one scene's camera properties took the identifiers of a Geometry Nodes modifier's in about
  one snapshot in three.  A reader resolves a data pointer among the blocks of the same
  data-block first, then among the data-blocks; the digest does the same and hashes what a
  pointer points to (the block's place in the file), not the identifier.  A pointer field
  (known from the file's ``DNA1`` block) that points to no block reads as NULL, and is hashed
  so: its identifier counted the pointers met before it, some of them runtime data (measured:
  a mesh's attribute pointers shifted after a render).
* **Uninitialised bytes.**  Blender 5.0 writes the global block (``FileGlobal``) from a partly
  uninitialised struct: the tail of its colour-space name and its padding hold stack contents.
  They are zeroed (the layout is read from the file's own ``DNA1`` block).
* **The thumbnail** (``TEST``) is left out.

The file format (Blender 5): the header ``BLENDER17-01v0500``, then blocks of a 32-byte header
(code, SDNA index, address, length, count) and ``length`` bytes, the last one ``ENDB``.
"""

from __future__ import annotations

import hashlib
import struct

import numpy as np

__all__ = ["content_digest"]

#: The start of a Blender 5 .blend file's header, and the header's length.
MAGIC, HEADER = b"BLENDER17-01v", 17
_BHEAD = struct.Struct("<4siQqq")
#: Blocks that are no data-block and hold no pointers to resolve.
_PLAIN = {b"DNA1", b"REND", b"ENDB"}
#: ``FileGlobal``'s fields, from the last ``DNA1`` block read (the same for one Blender build).
_GLOBAL_LAYOUT = {}


def _blocks(data):
    """``[(code, sdna, address, start, end), ...]`` of a Blender 5 .blend's bytes (``start``:
    the block header's offset, ``end``: the offset after its data); None if not one."""
    if not data.startswith(MAGIC):
        return None
    out, pos = [], HEADER
    while pos + _BHEAD.size <= len(data):
        code, sdna, old, length, _nr = _BHEAD.unpack_from(data, pos)
        end = pos + _BHEAD.size + length
        if length < 0 or end > len(data):
            return None
        out.append((code, sdna, old, pos, end))
        pos = end
        if code == b"ENDB":
            return out if pos == len(data) else None
    return None


def _sdna_structs(dna):
    """From a ``DNA1`` block's data (the file's own description of its structs): ``{struct
    name: [(field name, type name, offset, size), ...]}`` and, per struct index, ``(size,
    offsets of its pointers)`` (those of embedded structs and arrays included)."""
    def strings(pos):
        n, = struct.unpack_from("<i", dna, pos)
        pos += 4
        out = []
        for _ in range(n):
            end = dna.index(b"\0", pos)
            out.append(dna[pos:end].decode("latin-1"))
            pos = end + 1
        return out, (pos + 3) & ~3

    names, pos = strings(8)  # after "SDNA" "NAME"
    types, pos = strings(pos + 4)  # after "TYPE"
    tlen = struct.unpack_from(f"<{len(types)}h", dna, pos + 4)  # after "TLEN"
    pos = (pos + 4 + 2 * len(types) + 3) & ~3
    n, = struct.unpack_from("<i", dna, pos + 4)  # after "STRC"
    pos += 8
    out, order = {}, []
    for _ in range(n):
        t, nf = struct.unpack_from("<hh", dna, pos)
        f = struct.unpack_from(f"<{2 * nf}h", dna, pos + 4)
        pos += 4 + 4 * nf
        fields, off = [], 0
        for ft, fn in zip(f[::2], f[1::2]):
            name = names[fn]
            size = 8 if name.startswith(("*", "(*")) else tlen[ft]
            for dim in name.split("[")[1:]:
                size *= int(dim.rstrip("]"))
            fields.append((name, types[ft], off, size))
            off += size
        out[types[t]] = fields
        order.append((types[t], tlen[t]))
    pointers = {}

    def pointers_of(name):
        if name not in pointers:
            pointers[name] = []  # (no struct embeds itself)
            at = []
            for fname, ftype, off, size in out[name]:
                if fname.startswith(("*", "(*")):
                    at += range(off, off + size, 8)
                elif ftype in out and out[ftype]:
                    inner = pointers_of(ftype)
                    step = sum(f[3] for f in out[ftype])
                    at += [off + k + i for k in range(0, size, step) for i in inner]
            pointers[name] = at
        return pointers[name]

    layouts = [(size, np.array(pointers_of(name), np.int64)) for name, size in order]
    return out, layouts


def _clean_struct(body, fields):
    """``body`` with the bytes no reader looks at zeroed: ``_pad`` fields and what follows the
    first NUL of each ``char`` array."""
    body = bytearray(body)
    for name, ftype, off, size in fields:
        if name.lstrip("*").startswith("_pad"):
            body[off:off + size] = bytes(size)
        elif ftype == "char" and name.count("[") == 1 and not name.startswith("*"):
            end = body.find(b"\0", off, off + size)
            if end >= 0:
                body[end:off + size] = bytes(off + size - end)
    return bytes(body)


def content_digest(path):
    """SHA-256 (hex) of an uncompressed Blender 5 .blend file's content (see the module
    docstring); of its bytes as they are if it is not one.

    Parameters
    ----------
    path : str
        The file (e.g. a snapshot saved with ``compress=False``).

    Returns
    -------
    str
    """
    with open(path, "rb") as f:
        data = f.read()
    blocks = _blocks(data)
    dna = next((data[s + _BHEAD.size:e] for c, _, _, s, e in blocks or () if c == b"DNA1"), None)
    if dna is not None and _GLOBAL_LAYOUT.get("dna") != dna:  # parsed once per build
        try:
            structs, layouts = _sdna_structs(dna)
            _GLOBAL_LAYOUT.update(dna=dna, fields=structs.get("FileGlobal"), layouts=layouts)
        except (struct.error, ValueError, IndexError, KeyError):
            _GLOBAL_LAYOUT.update(dna=dna, fields=None, layouts=None)
    fields = _GLOBAL_LAYOUT.get("fields") if dna is not None else None
    layouts = _GLOBAL_LAYOUT.get("layouts")
    if fields is None:
        return hashlib.sha256(data).hexdigest()
    canon = bytearray(data)
    section, sections, is_id, offsets, pointer = -1, [], [], [], []
    for n, (code, sdna, old, start, end) in enumerate(blocks):
        body = start + _BHEAD.size
        if code == b"GLOB":
            if sum(f[3] for f in fields) != end - body:
                return hashlib.sha256(data).hexdigest()
            canon[body:end] = _clean_struct(data[body:end], fields)
        elif code == b"TEST":  # the thumbnail
            canon[body:end] = bytes(end - body)
        if code != b"DATA" or section < 0:
            section += 1  # a data-block's block and the DATA blocks after it
        sections.append(section)
        is_id.append(code not in _PLAIN and code not in (b"GLOB", b"TEST", b"DATA"))
        if old:  # the block's address: its place in the file (+ 1: never NULL)
            struct.pack_into("<Q", canon, start + 8, n + 1)
        nr, = struct.unpack_from("<q", data, start + 24)
        size, inner = layouts[sdna] if 0 < sdna < len(layouts) else (0, None)
        if code in _PLAIN or code == b"TEST":
            at = np.zeros(0, np.int64)
        elif size and nr > 0 and size * nr == end - body:  # structs: their pointer fields
            at = (body + np.arange(nr, dtype=np.int64)[:, None] * size + inner).ravel()
        else:  # raw data (arrays, or pointer arrays): every 8-byte word
            at = body + 8 * np.arange((end - body) // 8, dtype=np.int64)
        offsets.append(at)
        pointer.append(np.full(len(at), size > 0 and inner is not None and
                               size * nr == end - body))
    counts = np.array([len(a) for a in offsets])
    at = np.concatenate(offsets)
    is_pointer = np.concatenate(pointer)
    # The words as uint64, read through 8 views of the file (one per offset modulo 8).
    views = [np.frombuffer(canon, "<u8", (len(canon) - r) // 8, r) for r in range(8)]
    rows = [(at % 8 == r, r) for r in range(8)]
    words = np.empty(len(at), np.uint64)
    for m, r in rows:
        words[m] = views[r][(at[m] - r) // 8]
    olds = np.array([b[2] for b in blocks], np.uint64)
    order = np.argsort(olds, kind="stable")
    sorted_olds = olds[order]
    i = np.minimum(np.searchsorted(sorted_olds, words), len(olds) - 1)
    hit = (sorted_olds[i] == words) & (words != 0)
    shared = np.zeros(len(olds), bool)  # an address several blocks have
    same = sorted_olds[1:] == sorted_olds[:-1]
    shared[1:] |= same
    shared[:-1] |= same
    one = hit & ~shared[i]
    # A pointer field that is no block's address reads as NULL (Blender's reader finds no data
    # for it); a word of raw data that is none is data.
    words[is_pointer & ~hit] = 0
    words[one] = order[i[one]] + 1
    if (hit & shared[i]).any():  # rare: resolve each as Blender's reader does
        owner = np.repeat(np.arange(len(blocks)), counts)
        for w in np.nonzero(hit & shared[i])[0]:
            words[w] = _resolve_shared(int(words[w]), sections[owner[w]], olds, sections, is_id)
    for m, r in rows:
        views[r][(at[m] - r) // 8] = words[m]
    del views  # (the bytearray cannot be hashed while exported)
    return hashlib.sha256(canon).hexdigest()


def _resolve_shared(word, section, olds, sections, is_id):
    """The place (index + 1) a pointer ``word`` in ``section`` refers to when several blocks
    have that address: a block of its own data-block's section first (as Blender's reader
    resolves data pointers), else a data-block, else the first."""
    mine = np.nonzero(olds == np.uint64(word))[0]
    for n in mine:
        if sections[n] == section:
            return n + 1
    for n in mine:
        if is_id[n]:
            return n + 1
    return mine[0] + 1
