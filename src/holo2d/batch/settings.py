"""The settings of a batch: the options of ``holo2d extract`` (shared, not copied), output types.

A batch's raw gets exactly what ``holo2d extract`` gives with the same
options, so the settings are the keywords of the function that both run,
:func:`holo2d.extraction.extract_file`, with its defaults.
"""
from __future__ import annotations

import inspect
import json
from dataclasses import dataclass, field
from pathlib import Path

from holo2d.batch.discovery import _file_sha256
from holo2d.errors import InputError
from holo2d.methods import DEFAULT

#: keywords of :func:`holo2d.extraction.extract_file` that batch sets itself for each raw
NOT_PASSED = ("raw", "out", "patch_map", "save_camera", "overwrite", "read_ahead", "on_output")


def extract_parameters() -> list:
    """The keywords of ``holo2d extract`` (:func:`~holo2d.extraction.extract_file`) that a batch passes on."""
    from holo2d.extraction import extract_file
    return [p for p in inspect.signature(extract_file).parameters.values()
            if p.kind is p.KEYWORD_ONLY and p.name not in NOT_PASSED]


@dataclass(frozen=True)
class Settings:
    """The options of a batch: those of ``holo2d extract``, and the output types.

    Attributes
    ----------
    extract : dict
        Keyword arguments of :func:`holo2d.extraction.extract_file`, the
        options of ``holo2d extract`` as its command line parses them
        (:func:`holo2d.cli_batch.settings_from_args`); ``camera`` applies to
        every raw.  Missing keys take ``extract``'s defaults.
    patch_map : bool
        Also write each raw's patch-size map as ``<stem>_patch_map.npy`` (and
        its picture) beside its image.
    suffix : str
        Output type of still raws (``.png``, ``.tif``, ``.bmp``).
    video_suffix : str
        Output type of videos (``.mp4``, ``.mkv``, ...).
    """

    extract: dict = field(default_factory=dict)
    patch_map: bool = False
    suffix: str = ".png"
    video_suffix: str = ".mp4"

    def options(self) -> dict:
        """Every ``extract`` option: the given ones over ``extract``'s defaults."""
        return dict(_extract_defaults(), **self.extract) if self.extract.keys() != \
            _extract_names() else dict(self.extract)

    def to_json(self) -> dict:
        """The settings as the manifest holds them (JSON types; ``--camera`` by its content)."""
        opts = self.options()
        if opts.get("camera"):
            path = Path(opts["camera"])
            opts["camera"] = {"path": str(path.resolve()), "sha256": _file_sha256(path)}
        return json.loads(json.dumps({"extract": opts, "patch_map": self.patch_map,
                                      "suffix": self.suffix, "video_suffix": self.video_suffix},
                                     sort_keys=True, default=str))


def _extract_names() -> set:
    return {p.name for p in extract_parameters()}


def _extract_defaults() -> dict:
    """``holo2d extract``'s default value of every option that batch passes on."""
    return {p.name: p.default for p in extract_parameters()}


def check_settings(s: Settings, videos: bool = False) -> None:
    """Refuse options that would fail on every input, before any work (one line each).

    The rest (a malformed ``--pov``, an impossible geometry) is ``holo2d
    extract``'s to check, on each raw: its one-line error then stands in the
    record of every raw.
    """
    from holo2d import api

    o = s.options()
    method = o.get("method") or DEFAULT
    m = api.get_method(method)
    patch = o.get("patch")
    if m.takes_patch and not patch:
        raise InputError(f"method '{method}' needs a patch size; give --patch M "
                         "(the focus plane, in samples) or use --method dapbe")
    if s.patch_map and not m.has_patch_map:
        raise InputError(f"method '{method}' has no patch-size map; use dapbe, dme or dbe")
    if (o.get("side_by_side") or o.get("anaglyph")) and o.get("stereo") is None:
        raise InputError("--side-by-side and --anaglyph need --stereo BASELINE")
    if o.get("camera") and not Path(o["camera"]).is_file():
        raise InputError(f"camera file '{o['camera']}' not found; give a camera TOML file")
    if videos:
        if patch and ":" in str(patch):
            raise InputError("a --patch range gives several images per frame; give one M for "
                             "a batch with videos")
        if o.get("side_by_side") or o.get("anaglyph") or s.patch_map:
            raise InputError("--side-by-side, --anaglyph and --patch-map work on single images; "
                             "leave the videos out of this batch or drop them")
        if str(o.get("bits", 8)) != "8":
            raise InputError("a video file holds 8 bits per channel; use --bits 8 for a batch "
                             "with videos")
