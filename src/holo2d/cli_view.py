"""``holo2d view RAW``: explore a holoscopic image in the browser."""
from __future__ import annotations

import logging
import time

import click

from holo2d.cli import common_options
from holo2d.errors import InputError

log = logging.getLogger("holo2d")
HOST = "127.0.0.1"


def _check_port(port: int) -> None:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        try:
            sock.bind((HOST, port))
        except OSError as exc:
            raise InputError(f"cannot listen on {HOST}:{port} ({exc.strerror}); choose another "
                             "--port or stop the program that uses it") from None


def _check_raw(raw: str) -> None:
    """Refuse an unreadable raw before the server starts (the decoder's header check)."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(raw) as im:
            im.verify()
    except FileNotFoundError:
        raise InputError(f"cannot read '{raw}': no such file; give the path of a raw "
                         "holoscopic image") from None
    except (UnidentifiedImageError, OSError, SyntaxError) as exc:
        raise InputError(f"cannot read '{raw}' as an image ({exc}); give a PNG, TIFF, BMP "
                         "or JPEG raw") from None


@click.command("view", context_settings={"help_option_names": ["-h", "--help"]})
@click.argument("raw", type=click.Path())
@click.option("--camera", type=click.Path(dir_okay=False),
              help="Camera TOML file (SPEC §2); without it the grid is detected.")
@click.option("--port", type=click.IntRange(0, 65535), default=8642, show_default=True,
              help="Port on 127.0.0.1 (0: any free one).")
@click.option("--no-open", is_flag=True, help="Print the URL only; do not open a browser.")
@click.option("--height", type=click.IntRange(min=16), default=None,
              help="Height of the views [default: the X plane's, at most 720].")
@common_options
def view_command(raw, camera, port, no_open, height):
    """Explore RAW in the browser: method, focus, point of view, depth of field.

    The raw is calibrated and analysed once and kept in memory; every
    control re-renders from there.  The page offers each view as a PNG and
    as the `holo2d extract` command line that writes the same pixels.

    \b
    Examples:
      holo2d view raw.png
      holo2d view raw.png --camera cam.toml --port 9000 --no-open
    """
    import socket

    from holo2d.view.app import Loader
    from holo2d.view.state import Viewer

    t0 = time.monotonic()
    _check_raw(raw)
    if camera:
        from holo2d.camera import Camera
        Camera.load(camera)
    _check_port(port)

    def make():
        from holo2d.progress import progress
        stages = len(Viewer.STAGES) - (1 if camera else 0)
        bar = progress(total=stages, desc="analysing", unit="step")
        seen = []

        def step(name):
            if seen:
                bar.update(1)
            seen.append(name)
            if hasattr(bar, "set_description_str"):
                bar.set_description_str(name)
        try:
            v = Viewer(raw, camera, height, step=step)
            bar.update(1)
        finally:
            bar.close()
        log.info("analysed in %.2f s", time.monotonic() - t0)
        return v

    # the raw is read and analysed while the web framework loads
    loader = Loader(make).start()
    import uvicorn

    from holo2d.view.app import create_app

    app = create_app(loader)
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((HOST, port))
    except OSError as exc:
        raise InputError(f"cannot listen on {HOST}:{port} ({exc.strerror}); choose another "
                         "--port or stop the program that uses it") from None
    url = f"http://{HOST}:{sock.getsockname()[1]}/"
    click.echo(url)
    if not no_open:
        import webbrowser
        webbrowser.open(url)
    config = uvicorn.Config(app, log_level="warning", access_log=False, server_header=False,
                            timeout_graceful_shutdown=2)
    server = uvicorn.Server(config)

    def stop_on_failure():
        # a raw that cannot be analysed ends the command with its one line, as extract does
        loader.done.wait()
        if loader.error:
            server.should_exit = True

    import threading
    threading.Thread(target=stop_on_failure, name="holo2d-view-watch", daemon=True).start()
    server.run(sockets=[sock])
    if loader.error:
        raise InputError(loader.error)
