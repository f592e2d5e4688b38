"""The one module that talks to SUMO: finds it, starts it (libsumo or traci) and maps its errors.

libsumo runs SUMO inside this process and allows exactly one simulation per process: a second
``libsumo.start`` silently replaces the first, so two envs would share one simulation. This module
refuses that with a clear error. traci runs SUMO as a server process and allows many (and can drive
``sumo-gui``), at a large cost per call.

SUMO is looked up lazily, when a simulation is started, never at import time.
"""

from __future__ import annotations

import contextlib
import importlib
import io
import logging
import subprocess
import weakref
from collections.abc import Sequence
from functools import cache
from types import ModuleType
from typing import Any

log = logging.getLogger(__name__)

BACKENDS = ("libsumo", "traci")
INSTALL_HINT = "pip install eclipse-sumo libsumo sumolib traci"


class SumoError(RuntimeError):
    """SUMO is missing, broken, or failed while simulating; the message says what to do."""


class SumoNotFoundError(SumoError):
    """SUMO (or one of its Python packages) is not installed."""


#: The object that owns this process's libsumo simulation, if any.
_libsumo_owner: weakref.ref[Any] | None = None


def _import(name: str) -> ModuleType:
    try:
        return importlib.import_module(name)
    except ImportError as exc:
        raise SumoNotFoundError(f"cannot import {name} ({exc}); install SUMO with: {INSTALL_HINT}") from None


@cache
def binary(name: str = "sumo") -> str:
    """Path of a SUMO binary (``sumo``, ``sumo-gui``, ``netconvert``), found through sumolib."""
    sumolib = _import("sumolib")
    _import("libsumo")  # sets SUMO_HOME to the packaged sumo_data when it is not set
    path = str(sumolib.checkBinary(name))
    try:
        subprocess.run([path, "--version"], capture_output=True, check=True, timeout=30)
    except (OSError, subprocess.SubprocessError) as exc:
        raise SumoNotFoundError(
            f"SUMO binary {name!r} is missing or broken ({exc}); reinstall: {INSTALL_HINT}"
        ) from None
    return path


@cache
def version() -> str:
    """SUMO version string (part of every scenario cache key)."""
    out = subprocess.run([binary("sumo"), "--version"], capture_output=True, text=True, check=False).stdout
    first = out.splitlines()[0] if out else "unknown"
    return first.split()[-1] if first.startswith("Eclipse SUMO") else first


def error_types() -> tuple[type[BaseException], ...]:
    """Exception types SUMO raises through either backend."""
    types: list[type[BaseException]] = []
    for name in BACKENDS:
        try:
            mod = importlib.import_module(name)
        except ImportError:
            continue
        types += [mod.TraCIException, mod.FatalTraCIError]
    return tuple(types)


class Simulation:
    """A running SUMO simulation behind one of the two backends, with the same domain API.

    ``sim.vehicle``, ``sim.simulation``, ``sim.lane`` and ``sim.constants`` are the backend's own
    domain objects (libsumo modules or a traci connection's domains).
    """

    def __init__(self, backend: str = "libsumo", gui: bool = False) -> None:
        if backend not in BACKENDS:
            raise ValueError(f"unknown SUMO backend {backend!r}; choose one of {BACKENDS}")
        if gui and backend != "traci":
            raise ValueError("sumo-gui needs backend='traci' (libsumo runs SUMO in-process without a GUI)")
        self.backend = backend
        self.gui = gui
        self._conn: Any = None
        self._proc: subprocess.Popen[bytes] | None = None

    @property
    def constants(self) -> Any:
        """The backend's TraCI constants (variable ids such as ``VAR_POSITION``)."""
        return _import(self.backend).constants

    @property
    def running(self) -> bool:
        """Whether a simulation has been started and not closed."""
        return self._conn is not None

    def __getattr__(self, domain: str) -> Any:
        # Only reached for names not set in __init__: the SUMO domains.
        if domain.startswith("_") or self._conn is None:
            raise AttributeError(domain)
        return getattr(self._conn, domain)

    def start(self, args: Sequence[str]) -> None:
        """Start SUMO with these arguments (without the binary), or reload a running one with them."""
        if self._conn is not None:
            self._reload(args)
            return
        cmd = [binary("sumo-gui" if self.gui else "sumo"), *args]
        if self.backend == "libsumo":
            self._start_libsumo(cmd)
        else:
            self._start_traci(cmd)

    def _start_libsumo(self, cmd: list[str]) -> None:
        global _libsumo_owner
        owner = _libsumo_owner() if _libsumo_owner is not None else None
        if owner is not None and owner is not self and owner.running:
            raise SumoError(
                "a libsumo simulation is already running in this process and libsumo holds only one "
                "(a second env would silently share it): close the other env, use "
                "robustdrive.envs.make_vec_env (one subprocess per env) or backend='traci'"
            )
        libsumo = _import("libsumo")
        try:
            libsumo.start(cmd)
        except error_types() as exc:
            raise SumoError(f"SUMO failed to start: {exc}; check the scenario files and options") from None
        hold_xml_parser()
        self._conn = libsumo
        _libsumo_owner = weakref.ref(self)

    def _start_traci(self, cmd: list[str]) -> None:
        traci = _import("traci")
        sumolib = _import("sumolib")
        port = sumolib.miscutils.getFreeSocketPort()
        self._proc = subprocess.Popen(
            [*cmd, "--remote-port", str(port)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
        )
        try:
            # traci.start sleeps 1 s between connection attempts; connect directly with short waits.
            with contextlib.redirect_stdout(io.StringIO()):  # traci prints every failed attempt
                self._conn = traci.connect(port, numRetries=500, proc=self._proc, waitBetweenRetries=0.01)
        except error_types() as exc:
            err = self._proc.stderr.read().decode(errors="replace").strip() if self._proc.stderr else ""
            self._kill()
            raise SumoError(f"SUMO (traci) failed to start: {err.splitlines()[-1] if err else exc}") from None

    def _reload(self, args: Sequence[str]) -> None:
        try:
            self._conn.load(list(args))
        except error_types() as exc:
            if self.backend == "traci":  # a failed load kills the traci server
                self.close()
            raise SumoError(f"SUMO failed to load the scenario: {exc}") from None

    def step(self) -> None:
        """Advance one SUMO step."""
        self._conn.simulationStep()

    def close(self) -> None:
        """Stop SUMO; safe to call twice."""
        global _libsumo_owner
        if self._conn is None:
            return
        try:
            self._conn.close()
        except error_types() as exc:
            log.debug("ignoring error while closing SUMO: %s", exc)
        finally:
            self._conn = None
            if self.backend == "libsumo" and _libsumo_owner is not None and _libsumo_owner() is self:
                _libsumo_owner = None
            self._kill()

    def _kill(self) -> None:
        if self._proc is not None:
            if self._proc.poll() is None:
                self._proc.kill()
            self._proc.wait()
            if self._proc.stderr:
                self._proc.stderr.close()
            self._proc = None

    def __del__(self) -> None:
        with contextlib.suppress(Exception):  # at interpreter shutdown modules may already be gone
            self.close()


#: Xerces-C namespaces whose ``XMLPlatformUtils::Initialize`` :func:`hold_xml_parser` looks for.
_XERCES_VERSIONS = ("3_2", "3_3", "3_1", "4_0")
#: The rest of its mangled name: Initialize(const char*, const char*, PanicHandler*, MemoryManager*).
_XERCES_INITIALIZE = "16XMLPlatformUtils10InitializeEPKcS2_PNS_12PanicHandlerEPNS_13MemoryManagerE"


@cache
def hold_xml_parser() -> bool:
    """Keep libsumo's XML parser (Xerces-C) initialised for the rest of the process; whether it worked.

    SUMO initialises Xerces at every ``load`` and terminates it when the simulation closes, and each
    initialisation rebuilds Xerces' Unicode tables and transcoders: about a third of a ``load`` of the
    left-turn scenario (5.7 -> 3.9 ms measured). Xerces counts initialisations, so one more reference,
    taken here once libsumo has started, turns SUMO's later ones into counter updates. What SUMO parses
    is unchanged. Best effort: it looks for the Xerces library libsumo loaded (``/proc/self/maps``) and
    its entry point by name, and does nothing if either is missing (another platform or SUMO build).
    """
    import ctypes

    try:
        with open("/proc/self/maps") as f:
            paths = {line.split()[-1] for line in f if "libxerces-c" in line and "/" in line}
    except OSError:
        return False
    for path in sorted(paths):
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for v in _XERCES_VERSIONS:
            init = getattr(lib, f"_ZN11xercesc_{v}{_XERCES_INITIALIZE}", None)
            if init is not None:
                # Xerces is initialised already (libsumo started), so this only counts a reference.
                init.argtypes = [ctypes.c_char_p, ctypes.c_char_p, ctypes.c_void_p, ctypes.c_void_p]
                init.restype = None
                init(b"en_US", None, None, None)
                return True
    log.debug("Xerces-C not found in this process; every SUMO load initialises its XML parser")
    return False


def libsumo_in_use() -> bool:
    """Whether this process already runs a libsumo simulation."""
    owner = _libsumo_owner() if _libsumo_owner is not None else None
    return owner is not None and owner.running
