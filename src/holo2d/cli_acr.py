"""``holo2d acr``: run ACR test sessions in a browser and export their votes."""
from __future__ import annotations

import ipaddress
import logging
import sys
from pathlib import Path

import click

from holo2d.cli import common_options
from holo2d.errors import InputError

__all__ = ["acr_group"]

log = logging.getLogger("holo2d.acr")

_DB_HELP = ("Database URL (SQLAlchemy), e.g. postgresql+psycopg://user:pw@host/acr; "
            "default: SQLite file DATA_DIR/acr.sqlite3.")
_DATA_HELP = "Folder for the studies' images and the default database."


def _db_url(db, data_dir, *, create=True) -> str:
    from holo2d.acr.db import default_db_url

    if db:
        return db
    data_dir = Path(data_dir)
    if create:
        data_dir.mkdir(parents=True, exist_ok=True)
    return default_db_url(data_dir)


def _open(db, data_dir, *, must_exist=True):
    from holo2d.acr.db import init_db, make_engine, session_factory

    url = _db_url(db, data_dir, create=not must_exist)
    if must_exist and url.startswith("sqlite:///") and not Path(url[10:]).is_file():
        raise InputError(f"no database at {url[10:]}; give --db or --data-dir of a "
                         "running study")
    engine = make_engine(url)
    init_db(engine)
    return engine, session_factory(engine)


def _check_port(host: str, port: int) -> None:
    """Refuse, as bad input, an address that cannot be listened on."""
    import socket

    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as exc:
        raise InputError(f"--host {host}: {exc.strerror}; give an address of this "
                         "computer, e.g. 127.0.0.1 or 0.0.0.0") from None
    family, _, _, _, address = infos[0]
    with socket.socket(family, socket.SOCK_STREAM) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind(address)
        except OSError as exc:
            raise InputError(f"cannot listen on {host}:{port} ({exc.strerror}); choose "
                             "another --port or stop the program that uses it") from None


@click.group("acr")
def acr_group():
    """Subjective ACR tests (ITU-T P.910, thesis §5.3) in a browser.

    \b
    Examples:
      HOLO2D_ACR_PASSWORD=... holo2d acr serve --data-dir lab/
      holo2d acr create lab/images --name pilot --data-dir lab/
      holo2d acr export --data-dir lab/ --study pilot -o votes.csv
      holo2d acr export --data-dir lab/ --study pilot --mos -o mos.csv
    """


@acr_group.command("serve")
@click.option("--db", "db", metavar="URL", help=_DB_HELP)
@click.option("--data-dir", default="holo2d-acr", show_default=True,
              type=click.Path(file_okay=False), help=_DATA_HELP)
@click.option("--host", default="127.0.0.1", show_default=True,
              help="Address to listen on (0.0.0.0 for the lab network).")
@click.option("--port", default=8000, show_default=True, type=click.IntRange(1, 65535))
@click.option("--password", envvar="HOLO2D_ACR_PASSWORD", metavar="TEXT",
              help="Operator password (better: the environment variable "
                   "HOLO2D_ACR_PASSWORD, which other users cannot see).")
@click.option("--max-upload-mib", default=2048, show_default=True,
              type=click.IntRange(1, 1 << 20),
              help="Largest upload of a study's images, MiB (refused before it is read).")
@common_options
def serve(db, data_dir, host, port, password, max_upload_mib):
    """Run the ACR web app: operator pages at /op/, subject links from there."""
    from holo2d.acr.deps import check_operator_password

    check_operator_password(password)
    _check_port(host, port)
    import uvicorn

    from holo2d.acr.app import create_app

    app = create_app(_db_url(db, data_dir), password=password, data_dir=data_dir,
                     max_upload_bytes=max_upload_mib * 2**20)
    try:
        loopback = ipaddress.ip_address(host).is_loopback
    except ValueError:
        loopback = host == "localhost"
    if not loopback:
        click.echo("holo2d acr: warning: plain HTTP on the network; the password and the "
                   "votes travel unencrypted (put a TLS proxy in front outside a closed "
                   "lab network)", err=True)
    shown = f"[{host}]" if ":" in host else host
    click.echo(f"holo2d acr: operator pages at http://{shown}:{port}/op/ "
               "(any user name, the operator password)", err=True)
    verbose = logging.getLogger("holo2d").isEnabledFor(logging.INFO)
    uvicorn.run(app, host=host, port=port, log_level="info" if verbose else "warning",
                access_log=verbose, server_header=False, timeout_graceful_shutdown=5)


@acr_group.command("create")
@click.argument("folder", type=click.Path(file_okay=False))
@click.option("--name", required=True, help="Study name (unique).")
@click.option("--view", "view_s", default=10.0, show_default=True, help="View time, s.")
@click.option("--vote", "vote_s", default=10.0, show_default=True, help="Vote time, s.")
@click.option("--subjects", "n_subjects", default=32, show_default=True,
              help="Number of subjects planned.")
@click.option("--db", "db", metavar="URL", help=_DB_HELP)
@click.option("--data-dir", default="holo2d-acr", show_default=True,
              type=click.Path(file_okay=False), help=_DATA_HELP)
@common_options
def create(folder, name, view_s, vote_s, n_subjects, db, data_dir):
    """Create a study from FOLDER/training/ and FOLDER/test/ images (default labels)."""
    from holo2d.acr import core

    training, test = core.images_from_folder(folder)
    _, Session = _open(db, data_dir, must_exist=False)
    with Session() as session:
        study = core.create_study(session, data_dir,
                                  core.StudySettings(name=name, view_s=view_s, vote_s=vote_s,
                                                     n_subjects=n_subjects),
                                  training, test)
        click.echo(f"study {study.name!r} (id {study.id}): {len(training)} training, "
                   f"{len(test)} test images")


@acr_group.command("export")
@click.option("--study", "study_key", metavar="NAME", help="Study name or id "
              "(needed when the database holds several).")
@click.option("--mos", is_flag=True, help="MOS (0-4) with Student-t 95% CI per image, "
              "screening failures left out, instead of the raw votes.")
@click.option("--phase", type=click.Choice(["test", "training"]), default="test",
              show_default=True)
@click.option("-o", "--output", default="-", type=click.Path(dir_okay=False, allow_dash=True),
              help="CSV file to write (default: standard output).")
@click.option("--db", "db", metavar="URL", help=_DB_HELP)
@click.option("--data-dir", default="holo2d-acr", show_default=True,
              type=click.Path(file_okay=False), help=_DATA_HELP)
@common_options
def export(study_key, mos, phase, output, db, data_dir):
    """Write a study's votes (subject,image,vote,excluded) or its MOS as CSV."""
    from holo2d.acr import core
    from holo2d.acr.export import mos_csv, votes_csv

    _, Session = _open(db, data_dir)
    with Session() as session:
        study = core.find_study(session, study_key)
        text = (mos_csv if mos else votes_csv)(session, study, phase)
    if output == "-":
        sys.stdout.write(text)
        return
    from holo2d.io import atomic_write

    out = Path(output)
    if not out.parent.is_dir():
        raise InputError(f"-o {output}: folder {out.parent} does not exist; create it first")
    atomic_write(out, text.encode("utf-8"))
    log.info("wrote %s", out)
