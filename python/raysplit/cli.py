"""The Python package's ``raysplit`` command: ``raysplit view`` (the viewer, served from this
process) and ``raysplit render`` (a scene, volume file or saved PNG to an image). The Rust
command-line tool (``cargo install --path crates/raysplit-cli``) has every subcommand; this one
covers what a pip-only install needs."""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import webbrowser


def _view(args: argparse.Namespace) -> int:
    from ._raysplit import _Viewer

    core = _Viewer.open(
        args.scene,
        tf=args.tf,
        colormap=args.colormap,
        nan_value=args.nan_value,
        series=args.series,
        backend=args.backend,
        host=args.host,
        port=args.port,
    )
    url = core.url
    # Handlers first: a signal right after the address is printed stops the server cleanly.
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    if args.host not in ("127.0.0.1", "localhost", "::1"):
        print(
            f"warning: binding {args.host} lets other machines reach the viewer; the token in the address is all that guards it",
            file=sys.stderr,
        )
    print(f"raysplit view: {url}", flush=True)
    print("Ctrl-C to stop", file=sys.stderr)
    if not args.no_browser:
        webbrowser.open(url)
    while not stop.wait(0.2):
        pass
    core.close()
    return 0


def _render(args: argparse.Namespace) -> int:
    from . import _raysplit as rs

    size = None
    if args.size:
        w, _, h = args.size.lower().partition("x")
        size = (int(w), int(h))
    vol, tf, cam, opts = rs.load_scene(args.scene, size=size, series=args.series)
    img = rs.render(vol, tf, cam, **opts)
    rs.save_image(args.output, img)
    print(f"{opts['method']}: {img.shape[1]}×{img.shape[0]} → {args.output}", file=sys.stderr)
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="raysplit", description="Controlled-precision direct volume rendering")
    sub = p.add_subparsers(dest="command", required=True)
    v = sub.add_parser("view", help="open the interactive viewer in the browser")
    v.add_argument(
        "scene", nargs="?", help="scene, volume file, DICOM folder or a PNG raysplit saved (default: built-in scene)"
    )
    v.add_argument("--port", type=int, default=0, help="port (0: a free one)")
    v.add_argument("--host", default="127.0.0.1", help="address to bind")
    v.add_argument("--no-browser", action="store_true", help="do not open a browser")
    v.add_argument("--backend", default="cpu", choices=["cpu", "gpu"])
    v.add_argument("--tf", help="transfer function file replacing the scene's")
    v.add_argument("--colormap", help="the automatic TF with this built-in colormap")
    v.add_argument("--nan-value", type=float, help="replace NaN voxels by this value")
    v.add_argument("--series", help="the DICOM series of a folder holding several (SeriesInstanceUID or SeriesNumber)")
    r = sub.add_parser("render", help="render a scene, volume file or saved PNG to an image")
    r.add_argument("scene", nargs="?")
    r.add_argument("-o", "--output", default="raysplit.png")
    r.add_argument("--size", help="WxH")
    r.add_argument("--series", help="the DICOM series of a folder holding several")
    args = p.parse_args(argv)
    if args.command == "view" and args.tf and args.colormap:
        p.error("--tf cannot be used with --colormap")
    try:
        return _view(args) if args.command == "view" else _render(args)
    except (ValueError, OSError, RuntimeError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
