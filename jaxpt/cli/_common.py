"""What every subcommand shares: argument types that name the flag in their message, output
checks, the scene argument with its overrides and the one scene-loading path."""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

from jaxpt.options import INTEGRATORS, SAMPLERS

DEFAULT_SCENE = "data/cornell/scene.json"
IMAGE_SUFFIXES = (".png", ".exr", ".npy")
LINEAR_SUFFIXES = (".exr", ".npy")
MKDIR_NOTE = "missing folders are created"
#: The exit status after Ctrl-C (128 + SIGINT, as shells report it).
INTERRUPTED = 130


class CommandLineError(ValueError):
    """A bad value or combination of command-line values; the message names the flags."""


def default_scene() -> str:
    """The bundled Cornell box: ./data/cornell, the source checkout's, or the installed copy."""
    candidates = [Path(DEFAULT_SCENE), Path(__file__).resolve().parents[2] / DEFAULT_SCENE,
                  Path(sys.prefix) / "share" / "jaxpt" / "cornell" / "scene.json"]
    for c in candidates:
        if c.is_file():
            return str(c)
    return DEFAULT_SCENE


def version_string() -> str:
    """The installed package's version (the source tree's ``jaxpt.__version__`` if not installed)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("jaxpt")
    except PackageNotFoundError:
        from jaxpt import __version__

        return __version__


class InterruptDelivery:
    """Ctrl-C that always reaches the command: SIGINT raises ``KeyboardInterrupt`` in the main
    thread, as Python's own handler does, and raises it again every :attr:`REPEAT` seconds until
    the command has caught one (:meth:`acknowledge`).

    Python prints and ignores an exception raised inside a garbage-collector callback, and JAX
    installs one (``_xla_gc_callback``), which runs often while JAX traces: a Ctrl-C landing there
    was swallowed and the render ran on to its end (seen in a full test run, then in 3 of 3
    interrupted renders under load). The repeat comes from a helper thread
    (``_thread.interrupt_main``), so it lands outside the callback; the swallowed one is not
    printed (``sys.unraisablehook``)."""

    REPEAT = 0.3

    def __init__(self) -> None:
        self._pending = False
        self._previous = None
        self._hook = sys.unraisablehook

    def install(self) -> None:
        """Take over SIGINT (only in the main thread, and only where SIGINT is not ignored, as in
        a background job)."""
        import signal
        import threading

        if threading.current_thread() is not threading.main_thread():
            return
        if signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
            return
        self._previous = signal.signal(signal.SIGINT, self._handle)
        self._hook = sys.unraisablehook
        sys.unraisablehook = self._unraisable

    def uninstall(self) -> None:
        import signal

        self._pending = False
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)
            sys.unraisablehook = self._hook
            self._previous = None

    def acknowledge(self) -> None:
        """The command caught the interrupt: no more repeats, and a second Ctrl-C is ignored
        while it finishes (one line, a saved reference)."""
        import signal

        self._pending = False
        if self._previous is not None:
            signal.signal(signal.SIGINT, signal.SIG_IGN)

    def _unraisable(self, info) -> None:
        """A ``KeyboardInterrupt`` that Python could not raise (in a gc callback) is not printed:
        it is raised again (:meth:`_repeat`). Anything else goes to the previous hook."""
        if not (isinstance(info.exc_value, KeyboardInterrupt) and self._pending):
            self._hook(info)

    def _handle(self, signum, frame):
        import threading

        if not self._pending:
            self._pending = True
            threading.Thread(target=self._repeat, daemon=True).start()
        raise KeyboardInterrupt

    def _repeat(self) -> None:
        import _thread
        import time

        while True:
            time.sleep(self.REPEAT)
            if not self._pending:
                return
            _thread.interrupt_main()


#: The command line's SIGINT handling (installed by :func:`jaxpt.cli.main` for one command).
INTERRUPTS = InterruptDelivery()


def enable_compile_cache() -> None:
    """JAX's persistent compilation cache, so a second run of the same shapes starts fast."""
    import jax

    cache = os.environ.get("JAXPT_CACHE_DIR", str(Path.home() / ".cache" / "jaxpt" / "xla"))
    if cache.lower() in ("", "0", "off", "none"):
        return
    jax.config.update("jax_compilation_cache_dir", cache)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)


# ----------------------------------------------------------------------------------------------
# argument types: argparse reports their message as "argument --flag: MESSAGE" (exit 2)


def int_at_least(low: int, what: str):
    """An argparse type: an integer >= ``low`` (``what`` describes the range in the message)."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"must be {what}, got {value}")
        return value

    parse.__name__ = "integer"
    return parse


def float_in(low: float, high: float, what: str, *, closed_high: bool = False):
    """An argparse type: a finite float in ``(low, high)`` (``(low, high]`` with ``closed_high``)."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        ok = math.isfinite(value) and low < value and (value <= high if closed_high else value < high)
        if not ok:
            raise argparse.ArgumentTypeError(f"must be {what}, got {text}")
        return value

    parse.__name__ = "number"
    return parse


positive_int = int_at_least(1, "a positive integer")
nonnegative_int = int_at_least(0, "a non-negative integer")
depth_int = int_at_least(-1, "-1 (unbounded) or >= 0")
positive_float = float_in(0.0, math.inf, "a positive finite number")
nonnegative_float = float_in(-math.ulp(0.0), math.inf, "a finite number >= 0")


def check_output(path: str | None, flag: str, what: str, suffixes: tuple[str, ...]) -> None:
    """Raise :class:`CommandLineError` unless ``path`` (if given) ends in one of ``suffixes`` and
    can be written: not a folder, and either a writable file or a new name whose folder exists and
    takes a new file, or can be created (see :func:`check_writable`). Called before any work."""
    if path is None:
        return
    suffix = Path(path).suffix.lower()
    if suffix not in suffixes:
        raise CommandLineError(f"{flag} {path}: {what} must be {' or '.join(suffixes)}, "
                               f"got {suffix or 'no extension'!r}")
    check_writable(path, flag)


def check_writable(path: str, flag: str) -> None:
    """Raise :class:`CommandLineError` (naming ``flag``) unless ``path`` can be written, found by
    trying, without changing anything: an existing file is opened for appending (nothing is
    written); a new file's folder, or its nearest existing ancestor if folders are missing (they
    are created when the result is written), takes a probe file or folder that is removed at once.
    Trying is what tells: permission bits do not bind root, and ``/sys`` or a read-only mount
    refuses what they allow."""
    import tempfile

    target = Path(path).absolute()
    if target.is_dir():
        raise CommandLineError(f"{flag} {path}: is a folder")
    folder = target.parent
    while not folder.exists():  # missing folders are created when the result is written
        folder = folder.parent
    if not folder.is_dir():
        raise CommandLineError(f"{flag} {path}: {folder} is a file, not a folder")
    try:
        if target.exists():
            if not target.is_file():
                raise CommandLineError(f"{flag} {path}: is not a regular file")
            open(target, "ab").close()
        elif folder == target.parent:
            tempfile.TemporaryFile(dir=folder).close()
        else:
            os.rmdir(tempfile.mkdtemp(dir=folder, prefix=".jaxpt-probe-"))
    except OSError as exc:
        what = "the file" if target.exists() else f"the folder {folder}"
        raise CommandLineError(f"{flag} {path}: cannot be written ({what}: "
                               f"{exc.strerror or type(exc).__name__})") from None


def figure_suffixes() -> tuple[str, ...]:
    """The file types matplotlib can save a figure as (``.png``, ``.pdf``, ``.svg`` ...)."""
    from matplotlib.backend_bases import FigureCanvasBase

    preferred = [".png", ".pdf", ".svg"]
    others = sorted("." + e for e in FigureCanvasBase.get_supported_filetypes() if "." + e not in preferred)
    return tuple(preferred + others)


def check_figure(path: str | None, flag: str = "--figure") -> None:
    if path is not None:
        suffixes = figure_suffixes()
        if Path(path).suffix.lower() not in suffixes:
            raise CommandLineError(f"{flag} {path}: a figure must be .png, .pdf, .svg or another type "
                                   f"matplotlib writes ({', '.join(suffixes[3:])}), "
                                   f"got {Path(path).suffix.lower() or 'no extension'!r}")
        check_output(path, flag, "a figure", suffixes)


def check_batches(args) -> None:
    b = getattr(args, "batches", None)
    if b is not None and args.spp % b:
        raise CommandLineError(f"--batches {b} must divide --spp {args.spp} (each batch renders "
                               "spp / batches samples per pixel)")


class RecordGiven(argparse.Action):
    """Store the value and record that the flag was given on the command line (its ``dest`` in
    ``args.given``), so that a flag a command has no use for can be an error, not ignored."""

    def __call__(self, parser, namespace, values, option_string=None):
        setattr(namespace, self.dest, values)
        namespace.given = getattr(namespace, "given", frozenset()) | {self.dest}


def add_scene_args(p: argparse.ArgumentParser, *, spp: int | None, lanes: bool = True,
                   batches_help: str | None = None, sppm: bool = False) -> None:
    """The scene argument and its overrides; ``spp=None``: no ``--spp``/``--batches`` (reference);
    ``sppm``: ``--integrator`` also offers ``sppm`` (render only)."""
    p.add_argument("scene", nargs="?", default=None,
                   help="scene file: jaxpt JSON, Mitsuba 3 XML (.xml), glTF 2.0 (.gltf, .glb), or a mesh alone "
                        "(.obj, .ply, .stl: diffuse 0.5, a framing camera, a white sky) (default: the "
                        f"bundled Cornell box, {DEFAULT_SCENE}, or its installed copy)")
    p.add_argument("-D", "--define", action="append", default=[], metavar="NAME=VALUE", type=_definition,
                   help="Mitsuba XML: set a <default> parameter, as mitsuba -D (repeatable)")
    p.add_argument("--lenient", action="store_true",
                   help="Mitsuba XML: drop unsupported plugins with a warning instead of an error")
    if spp is not None:
        p.add_argument("--spp", type=positive_int, default=spp, action=RecordGiven,
                       help=f"samples per pixel (default {spp})")
        p.add_argument("--batches", type=positive_int, default=None,
                       help=batches_help or "independent batches for standard errors; must divide --spp "
                                            "(default: largest divisor of spp <= 16)")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="random seed, >= 0 (default 0)")
    p.add_argument("--look-at", nargs="+", default=None, metavar="X,Y,Z",
                   help="camera: EYE TARGET [UP], world units (replaces the scene's; a model without a camera "
                        "gets one that frames it)")
    p.add_argument("--fov", type=float, default=None, metavar="DEG",
                   help="camera field of view, degrees along the camera's fov axis")
    p.add_argument("--env", default=None, metavar="SPEC",
                   help="environment light: a radiance (1), an RGB radiance (1,0.9,0.8) or an image file "
                        "(equirectangular); replaces the scene's (a scene without an emitter gets a white sky 1)")
    p.add_argument("--width", type=positive_int, default=None, help="override the image width in pixels")
    p.add_argument("--height", type=positive_int, default=None, help="override the image height in pixels")
    p.add_argument("--max-depth", type=depth_int, default=None,
                   help="path segments (Mitsuba convention: 1 = emitters only, 2 = direct, -1 = unbounded; "
                        "default: the scene's)")
    p.add_argument("--rr-depth", type=positive_int, default=None,
                   help="Russian roulette from this depth (default: the scene's, else 5)")
    if lanes:
        p.add_argument("--lanes", type=positive_int, default=None,
                       help="paths in flight (memory bound; default 8192 on CPU, 262144 on GPU/other backends)")
    p.add_argument("--integrator", choices=[t for t in INTEGRATORS if sppm or t != "sppm"],
                   default=None,
                   help="estimator (default: the scene's, else mis)" + (
                       "; sppm = photon mapping, see --iterations" if sppm else ""))
    p.add_argument("--sampler", choices=SAMPLERS, default=None,
                   help="stratified or independent film/first-bounce samples (default: the scene's, "
                        "else stratified)")
    p.add_argument("--accel", default=None, metavar="NAME",
                   help="ray-query backend: auto (default: the Embree CPU engine where it loads, else brute "
                        "force up to 128 triangles and the JAX grid above), embree, bruteforce or grid")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _definition(text: str) -> tuple[str, str]:
    name, sep, value = text.partition("=")
    if not sep or not name.strip():
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    return name.strip(), value


def load_scene_args(args):
    """The scene of ``args.scene`` (default: the bundled Cornell box) with every override applied:
    the one scene-loading path of all commands."""
    from jaxpt.scene import load_scene
    from jaxpt.scene_defaults import SceneOverrides, parse_environment_spec, parse_look_at

    overrides = SceneOverrides(look_at=None if args.look_at is None else parse_look_at(args.look_at), fov=args.fov,
                               environment=None if args.env is None else parse_environment_spec(args.env))
    scene = load_scene(args.scene or default_scene(), params=dict(args.define) or None, lenient=args.lenient,
                       summary=lambda text: print(text, file=sys.stderr), accel_kind=args.accel,
                       overrides=overrides)
    return scene.with_settings(width=args.width, height=args.height, max_depth=args.max_depth,
                               rr_depth=args.rr_depth, integrator=args.integrator, sampler=args.sampler)


def write_json(path: str, data: dict) -> None:
    import json

    from jaxpt.io import written_whole

    with written_whole(path) as partial:
        partial.write_text(json.dumps(data, indent=2) + "\n")


def show_warning(command: str, fallback):
    """``warnings.showwarning`` for the command line: a :class:`JaxptWarning` as one line
    ``jaxpt COMMAND: warning: MESSAGE`` (no source location); others as Python shows them."""
    from jaxpt.diagnostics import JaxptWarning

    def show(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, JaxptWarning):
            print(f"jaxpt {command}: warning: {message}", file=sys.stderr if file is None else file)
        else:
            fallback(message, category, filename, lineno, file, line)

    return show


def command_error(command: str, message: object) -> int:
    print(f"jaxpt {command}: error: {message}", file=sys.stderr)
    return 2
