"""ITU-T P.910 ACR subjective tests in a browser (thesis §5.3).

``holo2d acr serve`` runs the web app (:func:`holo2d.acr.app.create_app`): the
operator creates a study from a folder of images, registers subjects with their
Snellen and Ishihara screening, and watches progress; each subject's browser
shows every image full screen for the view time, then a mid-grey screen with
the five ACR buttons for the vote time.  Votes go into a real database
(:mod:`holo2d.acr.db`, SQLite in WAL mode by default) and leave it as CSV
(:mod:`holo2d.acr.export`) for ``holo2d study``.

The web framework is imported only when the app is built, so that importing
this package (and ``holo2d --help``) stays fast.
"""

__all__ = ["create_app"]


def __getattr__(name):
    if name == "create_app":
        from holo2d.acr.app import create_app
        return create_app
    raise AttributeError(f"module 'holo2d.acr' has no attribute {name!r}")
