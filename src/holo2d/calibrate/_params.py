"""Tuning constants of the calibration stages (one place, with what each is for).
"""
from __future__ import annotations


#: smallest micro-image pitch looked for (px)
MIN_PITCH = 5.0
#: smallest image side (px)
MIN_SIDE = 48
#: samples per micro-image of the block-averaged image of the coarse stages
_SAMPLES = 14.0
#: samples of the block-averaged image whose spectrum refines the dominant lattice (a central
#: part of larger ones: the whole 6 Mpx one of a 6000 x 3996 raw took 0.77 s)
_SPECTRUM_PIXELS = 2.0 ** 21
#: pixel budget of the refinement stage (larger images are block-averaged)
_PIXELS = 3.0e6
#: ... and where the lattice fit over the whole image follows (it makes the lattice exact; the
#: refinement only has to bring it within a small fraction of a cycle over a tile)
_PIXELS_COARSE = 1.0e6
#: harmonics per direction the refinement reads where the lattice fit follows
_COARSE_HARMONICS = 5
#: micro-images in the window of the cut map (the whole image when it has fewer)
_CUT_CELLS = 2500
#: micro-images of the central crop on which other candidate lattices are compared
_ALT_CELLS = 800
#: fraction of each side tapered by the window of the refinement (:func:`_mean_free`)
_TAPER = 0.15
#: lags of the cut map, in units of the dominant period
_LAG_RANGE = (0.6, 1.5)
#: lens pitch / dominant period scanned by the lens-scale search
_SCALE_RANGE = (0.62, 1.65)
#: whitened log power a lattice peak needs to count as micro-lens structure
_PEAK_MIN = 4.0
#: a coarser lattice's first-shell peaks need this fraction of the strength of the lattice found
#: (:func:`holo2d.calibrate.candidates._fundamental`)
_SUB_PEAK = 0.5
#: cut energy (:func:`_cut_energy`) below which a periodic image is a texture, not micro-images
_CUT_ENERGY_MIN = 0.015
#: floor of the relative scatter of the harmonic estimates of one feature (:func:`_robust_mean`)
_SE_FLOOR = 3e-4
#: systematic relative error of the lens frequency read on the log intensity of a raw with
#: content (median 9e-4 on 60 sweep raws, against 5e-5 to 8e-5 for the cut lines and the edge
#: map, whose harmonics scatter as much but agree on the truth): it counts where the boundary
#: features are poor (smooth scenes), not where they are good
_LOG_BIAS = 5e-4
#: relative pitch difference between directions always taken as measurement noise (:func:`_regularise`)
_ANISO_MIN = 5e-4
#: candidate lattices scoring this fraction of the best are tried as well (:func:`_dominant_lattice`)
_FAMILY = 0.85
#: ... and for those of the other grid type at least _COARSE_RATIO times coarser than the strongest
_FAMILY_COARSE = 0.6
_COARSE_RATIO = 1.5
#: strongest spectral peaks through which candidate lattices are built
_LATTICE_PEAKS = 12
#: other candidate lattices are tried only with a rotation within this (degrees; micro-lens arrays are mounted aligned)
_ALT_ROTATION = 10.0
#: boundary features whose symmetry points differ by more than this (periods) disagree (:func:`_offset`)
_PHASE_AGREE = 0.02
#: fewer rows or columns of complete micro-images than this lower the confidence
_FEW_CELLS = 12
#: lens scales whose comb scores within this of the best are told apart by their 2D harmonics
_RIVAL = 0.9
#: evidence ratio a finer candidate lattice needs over one at a multiple of its period (:func:`_ranked`)
_HARMONIC_MARGIN = 1.3
#: the lens-scale search re-tries the direction this many half degrees either side (slanted
#: scenes repeat along directions up to 2 degrees off the lens grid's)
_ANGLE_STEPS = 4
#: a comb direction this far (degrees) from the dominant lattice's replaces it (:func:`_candidate`)
_ANGLE_OFF = 0.75
#: samples of a map read by each profile of the lens-scale search (every so many rows above)
_PROFILE_SAMPLES = 2.5e5
#: offset of the log intensity, relative to the mean
_LOG_EPS = 0.05
#: micro-images averaged into the mean micro-image of the aperture model
_APERTURE_CELLS = 150
#: a dark gap is darker than this fraction of the brightest ring of the mean micro-image
_GAP_DARK = 0.3
#: ... and falls there within this fraction of the inscribed radius (20 to 80 % of the drop)
_GAP_EDGE = 0.15
#: ... or within this many pixels (the blur of a rim by the pixels and the optics)
_GAP_BLUR = 1.5
#: samples of the vignetting profile over rho = r / aperture_radius in [0, 1]
_PROFILE_POINTS = 9
#: support margin of the lens lattice over its best rival from which the confidence factor is 1
_RIVAL_MARGIN = 6.0
#: a rival with this support, and at least _RIVAL_CLOSE of the lens lattice's, makes the grid ambiguous
_RIVAL_MIN = 8.0
_RIVAL_CLOSE = 0.5
#: tiles' phases this alike (coherence, :func:`holo2d.calibrate.fit.fit_lattice`) show the lens
#: lattice; below it a given lattice does not fit the raw (25 tiles of a lattice 2-10 % off:
#: 0.34-0.37; the right lattice on our synthetic raws: 0.65-0.93)
_FIT_COHERENT = 0.5
#: the whole-image lattice fit may move the detected pitch and rotation by this much (relative,
#: radians) at most: the detection is good to a few 1e-4, a larger step is no refinement of it
_FIT_MOVE = 3e-3
#: micro-images across (the shorter side) from which the lattice fit replaces the refined
#: lattice (below, the mean of the two is taken)
_FIT_CELLS = 48
#: the refined and the fitted lattice putting a corner's centre this far apart (px) ...
_DISAGREE_PX = 0.2
#: ... make the confidence at most this (below the warning threshold, holo2d.api.UNCERTAIN)
_DISAGREE_CONFIDENCE = 0.85
#: ... where a point its phases allow is this near (times the pitch) the detected centre (the
#: points are half a lattice vector apart: 0.43 of the pitch at the least, on hexagonal grids)
_FIT_OFFSET = 0.2
#: relative difference of a given pitch and the detected one that contradicts it
_CONTRADICTED = 2e-3
#: below this coherence of the tiles' phases at a given lattice, the pitch is checked by a
#: detection without it (the right lattice on our synthetic raws: 0.83-0.98; 1 % off: 0.59-0.67,
#: 5 % off: 0.51-0.57)
_FIT_CHECK = 0.75
#: the confidence of a calibration whose given pitch the raw contradicts, at most
_CONTRADICTED_CONFIDENCE = 0.5
