"""`skyroute view IMAGE`: perceive a drone photo once, then explore its routes in the
browser (start and goal by mouse, λ by slider, risk measure, downloads).

Options are checked (and the port bound) before any network runs, so a mistake is one
line and costs no time. The heavy modules (torch, starlette) load inside the handler.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import threading
import webbrowser
from pathlib import Path
from typing import Any

from skyroute import pipeline
from skyroute.cli.options import (
    PerceptionOptions,
    add_perception_options,
    image_read_once,
    metres_per_pixel,
    note,
    parse_perception_options,
    progress_printer,
    read_photo,
    sha256_of_file,
    warm_planner_in_background,
)
from skyroute.cli.route import warn_out_of_domain
from skyroute.io.frames import MapFrame
from skyroute.parsing import parse_number
from skyroute.pipeline import perceive
from skyroute.web.server import bind, host_warning, local_hosts, serve, url_of
from skyroute.web.viewer import Viewer

DEFAULT_PORT = 8000


def register(cli) -> None:
    """Add `view` to the `skyroute` command."""
    v = cli.sub.add_parser(
        "view", help="explore risk-aware routes on a drone photo in the browser",
        description="Perceive a drone photo once (as `skyroute plan` does; by default "
                    "the amodal network labels the ground under everything, or on a photo "
                    "unlike the synthetic city the segmenter labels what is seen), then serve a "
                    "local page: click start and goal, move lambda, change the risk "
                    "measure, switch layers, download the route files. Listens on "
                    "127.0.0.1 unless --host says otherwise.")
    v.add_argument("image", metavar="IMAGE", help="RGB image (PNG, JPEG, …) or GeoTIFF")
    v.add_argument("--port", default=str(DEFAULT_PORT), metavar="N",
                   help=f"TCP port ({DEFAULT_PORT}; 0 picks a free one)")
    v.add_argument("--host", default="127.0.0.1", metavar="ADDR",
                   help="address to listen on (127.0.0.1: this machine only)")
    v.add_argument("--no-browser", action="store_true", help="do not open a browser")
    add_perception_options(v)
    v.add_argument("--compare", action="store_true",
                   help="also perceive with the other modes (amodal, inpaint, raw), so the "
                        "page can switch between them (each costs its own network time)")
    v.add_argument("--quiet", action="store_true", help="no progress or note lines")
    v.set_defaults(handler=view_command)


def view_command(args: argparse.Namespace) -> int:
    """Handler of `skyroute view`: check, bind, perceive, then serve until Ctrl-C."""
    with image_read_once(args) as args_:
        return _view_command(args_)


def _view_command(args: argparse.Namespace) -> int:
    port = parse_number(args.port, "--port", integer=True, minimum=0, maximum=65535)
    opts = parse_perception_options(args)

    image, frame = read_photo(args.image)
    sock = bind(args.host, port)
    try:
        # loopback or not as the OS bound it (127.1, 2130706433 and ::ffff:127.0.0.1 are)
        loopback = local_hosts(sock, ()) is not None
        warning = None if loopback else host_warning(args.host)
        if warning:
            print(f"skyroute: warning: {warning}", file=sys.stderr, flush=True)
        imports = _import_in_background("skyroute.web.app", "uvicorn")

        viewer = build_viewer(image, frame, opts, image_path=args.image,
                              image_name=args.image_given,
                              progress=progress_printer(args.quiet), compare=args.compare,
                              on_perceived=warn_out_of_domain)  # as `plan` says it
        imports.join()
        first = next(iter(viewer.perceptions.values()))
        if not args.quiet:
            for msg in first.notes:  # what auto chose, as `plan`'s notes say it
                note(msg)
            if viewer.metres_per_pixel_source == "assumed":
                note(f"resolution unknown: assumed {viewer.metres_per_pixel} m per pixel "
                      "(give --resolution or --camera)")
        from skyroute.web.app import LOCAL_HOSTS, create_app  # lazy: numba, starlette

        app = create_app(viewer, allowed_hosts=local_hosts(sock, LOCAL_HOSTS))
        url = url_of(sock)
        print(f"skyroute: viewer at {url} (Ctrl-C to stop)", flush=True)
        on_ready = None if args.no_browser else (lambda: _open_browser(url))
        try:
            serve(app, sock, on_ready=on_ready)
        except KeyboardInterrupt:
            pass
    finally:
        sock.close()
    return 0


def build_viewer(image: Any, frame: Any, opts: PerceptionOptions, *, image_path: str,
                 progress=None, models=None, compare: bool = False,
                 on_perceived=None, image_name: str | None = None):
    """Perceive `image` as `skyroute plan` would with `opts` and wrap it in a `Viewer`.

    The viewer holds perceptions by name: the one `opts` asks for first, and with
    `compare` every other mode too (inpaint with `opts`' fill or the default one).
    `on_perceived(perception)` runs on the first perception as soon as it is made.
    """

    shape = image.shape[:2]
    mpp, mpp_source = metres_per_pixel(opts.resolution, opts.camera, frame, shape)
    nadir = opts.nadir(frame)
    if frame is None:
        frame = MapFrame.local(shape[0], mpp)
    warm = warm_planner_in_background()
    kwargs = dict(perception=opts.perception, masker=opts.masker(shape),
                  inpainter=opts.inpainter, samples=opts.samples,
                  seed=opts.seed, camera=opts.camera, kernel=opts.kernel,
                  models=models, progress=progress,
                  resolution=None if mpp_source == "assumed" else mpp, nadir=nadir)
    first = perceive(image, **kwargs)
    if on_perceived is not None:
        on_perceived(first)
    perceptions = {first.perception: first}  # named by the mode that ran (auto's choice)
    if compare:
        for mode in pipeline.PERCEPTIONS:  # at the call: a mode registered later is in it
            if mode not in perceptions and mode != "auto":  # auto is one of the others
                fill = opts.inpainter if mode == "inpaint" and opts.inpainter != "none" \
                    else None
                perceptions[mode] = perceive(image, **{**kwargs, "perception": mode,
                                                        "inpainter": fill})
    warm.join(timeout=30.0)
    if progress:
        progress("starting the viewer")
    shown = image_path if image_name is None else image_name
    inputs = {"image": str(shown), "image_sha256": sha256_of_file(image_path),
              **opts.summary_inputs()}
    return Viewer(perceptions, frame=frame, metres_per_pixel=mpp,
                  metres_per_pixel_source=mpp_source, class_costs=opts.class_costs,
                  alpha=opts.alpha, image_name=_display_name(shown), inputs=inputs)


def _display_name(path: str) -> str:
    return Path(path).name


def _import_in_background(*modules: str):
    """Import the server's modules on a thread while the networks run (they release the
    GIL): the page is up about 0.3 s sooner."""

    def work() -> None:
        for name in modules:
            importlib.import_module(name)

    thread = threading.Thread(target=work, name="skyroute-view-imports", daemon=True)
    thread.start()
    return thread


def _open_browser(url: str) -> None:
    try:
        if not webbrowser.open(url):
            print(f"skyroute: no browser found; open {url}", file=sys.stderr, flush=True)
    except webbrowser.Error:
        print(f"skyroute: cannot open a browser; open {url}", file=sys.stderr, flush=True)
