"""Rebuild holo2d's extraction-quality index ``hiq`` (``holo2d.metrics.hiq``) from diverse content.

Held-out protocol (fixed before any feature or hyper-parameter was chosen)
--------------------------------------------------------------------------
Every training scene has a *content source* and a *camera family*:

content sources (:data:`SOURCES`)
    ``photo``    scikit-image's natural photographs and photographed textures;
    ``noise``    procedural spectral noise (fractional Brownian, 1/f^beta, coloured);
    ``pattern``  gratings, checkers, plaids, dots and warped stripes;
    ``text``     text and line art (Pillow's font, lines, polygon outlines);
    ``smooth``   gradients and low-texture regions (soft blobs, very smooth noise);
    ``synth``    :func:`holo2d.synth.synthesize`'s scenes, rendered by
                 :mod:`holo2d.synth.render` (the generator the methods were designed with);
    ``cells``    Voronoi cell mosaics (flat cells, dark cracks, speckle).
camera families (:data:`CAMERA_FAMILIES`)
    ``square-upright``, ``square-inverted``, ``hex-upright``, ``hex-inverted``
    (grid x Keplerian inversion; pitch 14-80 px, circular or square apertures,
    vignetting, noise, blur and JPEG vary inside every family).

The **final test set** is every scene whose source is :data:`FINAL_SOURCE`
(``cells``) *or* whose camera family is :data:`FINAL_CAMERA` (``hex-inverted``).
These scenes are rendered with the rest but are never fitted on and never
scored while features, target or hyper-parameters are chosen: ``fit`` leaves
them out, and only ``final`` (run once, for the shipped model) rates them.
Development figures are leave-one-source-out and leave-one-camera-family-out
folds on the remaining scenes (scikit-learn's ``LeaveOneGroupOut``).  The real
capture georgiev_253a is a check only (docs/metrics.md), never training data.
"""
from __future__ import annotations

#: the content sources of the training scenes (module docstring)
SOURCES = ("photo", "noise", "pattern", "text", "smooth", "synth", "cells")
#: the camera families (grid x inversion)
CAMERA_FAMILIES = ("square-upright", "square-inverted", "hex-upright", "hex-inverted")
#: the content source held out as the final test set
FINAL_SOURCE = "cells"
#: the camera family held out as the final test set
FINAL_CAMERA = "hex-inverted"
