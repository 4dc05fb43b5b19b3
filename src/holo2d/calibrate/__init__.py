"""Automatic detection of the micro-image structure (calibration).

``calibrate(raw)`` estimates the :class:`~holo2d.camera.Camera` of a raw
holoscopic image from the image alone, or from a white (flat-field) image:
the pitch in x and y to a small fraction of a pixel, the grid offset and
rotation, square or hexagonal grid, the window of complete micro-images
(``crop``) and whether the micro-images are inverted.  This is the first
future-work item of the thesis (§7.2.1); §6.1.1 shows what imperfect
geometry does to an extraction.

The trap
--------
The periodogram (or autocorrelation) of a raw image shows *two* lattices
with the same directions: the lens grid, pitch ``p``, and the distance at
which the *content* repeats, ``p + M`` for inverted and ``p - M`` for
upright micro-images (``M`` the patch size of SPEC §3, which changes with
depth).  With dark borders or strong vignetting the lens grid dominates; on
images without them (Raytrix, integral images on a black background) the
content repeat dominates and is *not* the pitch.  So the lens grid is
measured on what the lenses themselves leave in the image, and the content
repeat only gives the lattice directions, a cross-check, and the sign of the
disparity (the inversion).

Method
------
1. **Dominant lattice.**  Peaks of the whitened Welch power spectrum
   (:func:`skimage.feature.peak_local_max`) give the directions and the grid
   type (peaks 90 or 60 degrees apart) and a coarse period, lens or content
   (:func:`_dominant_lattice`); distinct candidate lattices scoring nearly as
   well (another grid type or period: large hexagonal pitches, textures
   finer than the micro-images) are kept.  Per candidate the image is
   block-averaged to about 14 samples per micro-image and the lattice
   direction refined on the angular profile of its spectrum.
2. **Lens-locked maps.**  The cut map (:func:`_cut_map`): content repeats
   from one micro-image to the next except within ``M`` of a lens boundary;
   for every pixel the best match over a range of lags along a lattice
   direction (0.6-1.5 times the dominant period, so each depth finds its
   own) leaves a residual that falls to zero just after each lens boundary
   and rises from zero just before the next one; the positive parts of
   those two derivatives mark the boundaries themselves, whatever the
   content and the depth.  The edge map (:func:`_edge_map`): the steps
   across the direction, normalised by the local mean (vignetting) --
   robust where vignetting and noise swamp the residuals of the cut map.
3. **Lens scale.**  Projected on each lattice direction (turned together
   by up to 2 degrees: slanted scenes repeat along tilted directions), both
   maps are combs at the lens period; their harmonic scores over candidate
   periods of 0.62-1.65 times the dominant one, summed, pick it
   (:func:`_lens_scale`); near-equal rivals are told apart by their 2D
   harmonics (:func:`_comb_snr`).  Of several candidate lattices, each
   scored on as many of its own micro-images, the one with the strongest
   comb wins (a coarser one at a whole multiple of the period unless clearly
   weaker, :func:`_ranked`).
4. **Refinement.**  Each harmonic of the lens lattice along each direction
   is located as the peak of the 2D Fourier transform of three lens-locked
   features (the gradient inside the cut strips, the edge map, the log
   intensity), read without a Hann window so that the peaks stay narrow
   next to the content repeat.  Per feature a robust mean over the
   harmonics and its standard error; the features are combined by inverse
   variance (:func:`_combine`: the log intensity counts on smooth,
   vignetted scenes and hardly on textured ones).  A least-squares fit of
   the reciprocal basis gives pitch and rotation; one pitch for all
   directions unless they measurably differ (:func:`_regularise`).
5. **Offset.**  The symmetry axes of the boundary lines (cut lines or edge
   map, whichever is the clearer) along each direction
   (:func:`_symmetry`, :func:`_offset`).
6. **Inversion.**  The cross-power spectra of neighbouring micro-images (the
   mean micro-image divided out) are summed; the peak is the content shift
   ``M`` between neighbours, forward (positive) for inverted micro-images.
7. **Crop.**  The window of complete micro-images
   (:func:`holo2d.preprocess.complete_window`).

Stages (one module each): :mod:`.candidates` (1-3), :mod:`.refine` (4),
:mod:`.offset` (5), :mod:`.inversion` (6), :mod:`.aperture` (the lens
aperture), :mod:`.confidence`; :mod:`.pipeline` runs them; ``holo2d calibrate`` is
:mod:`holo2d.cli_calibrate`.

The camera returned uses float centres (SPEC §2): pitch, offset and rotation
are not rounded; :func:`holo2d.camera.light_field` resamples the complete
micro-images once on that grid.  Coordinates follow SPEC §1 (continuous,
pixel centres at ``i + 0.5``).
"""
from holo2d.calibrate.pipeline import Calibration, calibrate

__all__ = ["Calibration", "calibrate"]
