# SPDX-License-Identifier: GPL-3.0-or-later
"""The relativistic lens in numpy: the reference the compositor node group is tested against.

For every output pixel (docs/how-it-works.md, "How it works"):

1. ``d_obs``: its viewing direction in the observer's frame (:class:`.camera.CameraModel`);
2. ``d_rest = obs_to_rest(d_obs, beta)`` (aberration) and ``D = gamma (1 - beta . d_obs)``;
3. each basis radiance map ``c_j`` is sampled bilinearly along ``d_rest``;
4. ``c' = sum_j c_j * X_j(D) / X_j(1)`` through the Doppler–searchlight LUT (or the plain sum for
   geometry only), times ``2 ** exposure``.

This module is independent of Blender's compositor, so agreement between the two is a real test.
"""

from __future__ import annotations

import numpy as np

from . import optics, sphere

__all__ = ["EFFECTS", "observer_rays", "relativistic_image"]

#: The effects switch (the seed's Fig. 3 b, c, d).
EFFECTS = ("geometry", "doppler", "all")


def observer_rays(camera, beta):
    """Per-pixel ``(d_obs, d_rest, D)`` for a camera moving with world-frame velocity ``beta``.

    Returns
    -------
    tuple of numpy.ndarray
        ``d_obs`` and ``d_rest`` of shape ``(H, W, 3)`` and ``D`` of shape ``(H, W)``, top row
        first.
    """
    b = optics.validate_beta(beta)
    d_obs = camera.world_directions()
    return d_obs, optics.obs_to_rest(d_obs, b), optics.doppler_factor(d_obs, b)


def relativistic_image(basis_maps, camera, beta, lut=None, effects="all", exposure=0.0,
                       varying=None, table=None):
    """Render the moving observer's view from equirectangular basis maps.

    Parameters
    ----------
    basis_maps : sequence of numpy.ndarray
        One world-aligned equirectangular map ``(h, w, 3)`` per basis, in the LUT's basis order.
    camera : CameraModel
    beta : array_like
        Observer velocity over c, world frame.
    lut : DopplerLUT, optional
        Needed unless ``effects == 'geometry'``.
    effects : {'geometry', 'doppler', 'all'}
    exposure : float
        Stops.
    varying : tuple of numpy.ndarray, optional
        ``(colour, weighted)`` maps of light with a driven Blackbody temperature
        (:attr:`.radiance_map.RadianceMap.varying`): sampled like the bases and shifted by
        each pixel's own temperature (:meth:`.vartemp.PlanckTable.apply`, ln T =
        weighted / Y(colour) after the bilinear sampling); needs ``table``.
    table : PlanckTable, optional

    Returns
    -------
    numpy.ndarray
        ``(H, W, 3)`` float32 scene-linear image, top row first.
    """
    if effects not in EFFECTS:
        raise ValueError(f"effects must be one of {EFFECTS}, got {effects!r}")
    if effects != "geometry" and lut is None:
        raise ValueError("the Doppler and searchlight effects need a LUT")
    _, d_rest, dop = observer_rays(camera, beta)
    samples = np.stack([sphere.sample_equirect(m[..., :3], d_rest) for m in basis_maps])
    if effects == "geometry":
        out = samples.sum(axis=0)
    else:
        out = lut.apply(samples, dop, effects)
    if varying is not None:
        if table is None:
            raise ValueError("varying-temperature maps need a PlanckTable")
        c = sphere.sample_equirect(np.asarray(varying[0])[..., :3], d_rest)
        a = sphere.sample_equirect(np.repeat(np.asarray(varying[1])[..., :1], 3, axis=-1),
                                   d_rest)[..., 0]
        out = out + table.apply(c, a, dop, effects)
    return (out * 2.0 ** exposure).astype(np.float32)
