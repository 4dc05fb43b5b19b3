"""Synthetic holoscopic scenes with ground truth (SPEC §3-§4).

No published holoscopic image comes with its true 2D picture, so holo2d
renders its own: a layered scene (textures in the virtual-image plane X, each
with a coverage mask and a patch size ``M``) is imaged by a focused-plenoptic
camera model (:func:`render_raw`), and the all-in-focus ground truth
(:func:`ground_truth`), the patch-size maps (:func:`patch_size_map`) and
depth-edge masks (:func:`depth_edge_mask`) follow from the same layers, and so
does the depth-of-field reference (:func:`dof_ground_truth`).

>>> from holo2d.synth import synthesize
>>> s = synthesize("three_planes")            # 10 x 8 micro-images, pitch 36
>>> s.raw.shape, s.patch_map().shape
((288, 360, 3), (8, 10))

Plenoptic 1.0 raws (micro-lenses in the image plane, each micro-image an
image of the pupil) with their ground truth come from :func:`plenoptic1_raw`.

The command line is ``holo2d synth SCENE -o DIR`` (:mod:`holo2d.cli_synth`).
"""
from holo2d.synth.render import (BAYER_PATTERN, area_average, depth_edge_mask, extent,
                                 ground_truth, patch_size_map, preprocessed_shape, render_raw)
from holo2d.synth.plenoptic1 import Plenoptic1, plenoptic1_raw
from holo2d.synth.dof import dof_ground_truth
from holo2d.synth.layers import Layer, Scene
from holo2d.synth.catalogue import SCENES, SceneBuilder, build_scene, scene_names
from holo2d.synth.synthetic import (DEFAULT_MICRO_IMAGES, DEFAULT_PITCH, Synthetic,
                                    default_shape, synthesize)

__all__ = ["Layer", "Scene", "SCENES", "SceneBuilder", "build_scene", "scene_names",
           "render_raw", "ground_truth", "patch_size_map", "depth_edge_mask", "extent",
           "preprocessed_shape", "area_average", "BAYER_PATTERN", "Synthetic", "synthesize",
           "default_shape", "DEFAULT_PITCH", "DEFAULT_MICRO_IMAGES",
           "Plenoptic1", "plenoptic1_raw", "dof_ground_truth"]
