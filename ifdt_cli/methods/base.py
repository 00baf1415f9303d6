"""What every decomposition method shares: its interface, its columns and the registry.

A method sees only valid samples (every reading finite) and returns their compensating forces
with a status per sample as a :class:`~ifdt_cli.model.Decomposition`; :func:`decompose` handles
missing and failed samples, derives the manipulating forces f_m = f - f_c (eq. 1), the objective
|f_c|^2 (eq. 9) and the bounding-constraint check (eq. 6), so no method repeats them, and returns
the same type for all samples. Where contacts transmit torques (:class:`Contacts`) the same holds
for wrenches in the metric of docs/design.md, section 10: tau_m = tau - tau_c, the objective
sum |f_c|^2 + |tau_c|^2 / L^2 and the check in that metric.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from functools import cached_property
from importlib import import_module
from typing import Any, ClassVar

import numpy as np

from ..columns import Column
from ..contacts import Contacts
from ..errors import MethodError
from ..model import Decomposition, Status

OK, EMPTY, FAILED, MISSING = Status.OK, Status.EMPTY, Status.FAILED, Status.MISSING


class Method(ABC):
    """A decomposition method. Subclasses set ``name`` and implement :meth:`solve`."""

    name: ClassVar[str] = ""
    summary: ClassVar[str] = ""
    #: option names this method accepts, with defaults
    defaults: ClassVar[dict[str, Any]] = {}
    #: the per-sample columns this method adds to the results table (its diagnostics)
    columns: ClassVar[tuple[Column, ...]] = ()
    #: whether the method decomposes wrenches (:meth:`solve_wrench`); others take point contacts only
    wrenches: ClassVar[bool] = False

    @cached_property
    def column_defaults(self) -> dict[str, tuple[Any, type]]:
        """Each declared column's (missing value, dtype) by name, looked up once per method (every
        decompose call fills them)."""
        return {c.name: (c.missing, c.dtype) for c in self.columns}

    def check(self, n_contacts: int, dims: int) -> None:
        """Raise MethodError if this method cannot handle the problem shape at all."""

    def concurrent(self, options: Mapping[str, Any]) -> bool:
        """Whether, with these options, several chunks of samples may be decomposed at once in
        threads of one process: only where the method's work releases the GIL (compiled code) and
        its calls share no state. The default is no; one thread is never wrong."""
        return False

    def new_state(self) -> Any:
        """What this method carries from sample to sample of a trial when it is given the trial in
        consecutive pieces (:class:`Carry`), or None where each sample stands on its own."""
        return None

    def layout_options(self, layout: Any) -> dict[str, Any]:
        """Options this method takes from a sensor layout (e.g. normals and friction)."""
        return {}

    @abstractmethod
    def solve(self, forces: np.ndarray, contact_positions: np.ndarray, restart: np.ndarray,
              **options: Any) -> Decomposition:
        """Decompose valid samples.

        forces: (S, N, d) [N, object frame]; contact_positions: (N, d) [m, object frame];
        restart: (S,) bool, True where the sample does not follow the previous one (first sample,
        after a gap or a failure), so a sequential solver must not warm-start from it. A method
        whose new_state is not None also takes ``state``: that object, carried from the previous
        call on the same trial (and updated).
        Returns the decomposition of the S samples, its diagnostics holding :attr:`columns`;
        rows whose status is not ``ok`` may hold anything.
        """

    def solve_wrench(self, forces: np.ndarray, torques: np.ndarray, contact_positions: np.ndarray,
                     contacts: Contacts, restart: np.ndarray, **options: Any) -> Decomposition:
        """Decompose valid samples of contacts that transmit torques (only where ``wrenches``).

        forces: (S, N, d) [N]; torques: (S, N, 3) [N m, object frame, about each contact point],
        already what each contact transmits (Contacts.transmitted); the decomposition carries both
        compensating (S, N, d) [N] and compensating_torques (S, N, 3) [N m].
        """
        raise MethodError(f"method '{self.name}' decomposes point contacts only",
                          fix="use --method ifdt or vl for soft_finger and wrench contacts.")


class _Registry(Mapping):
    """Methods by name, each imported on first use: its name maps to "module:Class" until then,
    so listing the names (or reading results) never loads CasADi or numba."""

    def __init__(self, paths: dict[str, str]):
        self._paths = dict(paths)
        self._loaded: dict[str, Method] = {}

    def add(self, cls: type[Method]) -> None:
        self._paths.setdefault(cls.name, f"{cls.__module__}:{cls.__qualname__}")
        self._loaded[cls.name] = cls()

    def remove(self, name: str) -> None:
        """Forget a method a user registered; the built-in ones stay."""
        if name in BUILT_IN:
            raise MethodError(f"method '{name}' comes with ifdt and cannot be removed")
        self._paths.pop(name, None)
        self._loaded.pop(name, None)

    def __getitem__(self, name: str) -> Method:
        if name not in self._loaded:
            module, _, qualname = self._paths[name].partition(":")
            cls = getattr(import_module(module), qualname)
            if name not in self._loaded:   # the import may have registered it already
                self._loaded[name] = cls()
        return self._loaded[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._paths)

    def __len__(self) -> int:
        return len(self._paths)


#: the methods that come with ifdt, in the order of their columns in the results schema
BUILT_IN = {
    "vl": "ifdt_cli.methods.vl:VirtualLinkage",
    "ifdt": "ifdt_cli.methods.ifdt:Ifdt",
    "yn": "ifdt_cli.methods.yn:YoshikawaNagai",
    "two-finger": "ifdt_cli.methods.two_finger:TwoFinger",
}
METHODS = _Registry(BUILT_IN)


def register(cls: type[Method]) -> type[Method]:
    """Class decorator: add a method to the registry under its ``name``."""
    METHODS.add(cls)
    return cls


def get_method(name: str) -> Method:
    """The registered method called ``name``; MethodError lists the known ones otherwise."""
    if name not in METHODS:
        known = "; ".join(f"{m} ({METHODS[m].summary})" for m in sorted(METHODS))
        raise MethodError(f"unknown method '{name}'", fix=f"use one of: {known}.")
    return METHODS[name]


@dataclass
class Carry:
    """What :func:`decompose` carries from one call to the next where the calls are given
    consecutive samples of one trial (a stepping caller): the method's state (Method.new_state)
    and whether the last sample of the previous call was decomposed (the next one follows it).
    The calls' results are then those of one call on all their samples (docs/online.md)."""

    state: Any = None
    follows: bool = False


def decompose(forces: np.ndarray, contact_positions: np.ndarray, method: str = "ifdt",
              carry: Carry | None = None, torques: np.ndarray | None = None, contacts: Contacts | None = None,
              **options: Any) -> Decomposition:
    """Decompose interaction forces (and torques) into compensating and manipulating parts.

    forces: (S, N, d) or (N, d) [N, object frame]; samples with any non-finite value get status
    ``missing``, samples whose result the method returns as ``ok`` but not finite ``failed``.
    contact_positions: (N, d) [m, object frame]. method: a registered name (``ifdt``, ``vl``,
    ``yn``, ``two-finger``). carry: a Carry handed from call to call, where the calls decompose
    consecutive pieces of one trial (updated here). options: method options (see each method's
    ``defaults``).
    contacts: the contact models and the metric's length (``Layout.contacts()``); where some
    contact transmits a torque, torques (S, N, 3) or (N, 3) [N m, object frame, about each contact
    point] are decomposed too (each first reduced to what its contact transmits). None, or point
    contacts only: forces alone, as for force pads.
    """
    impl = get_method(method)
    f = np.asarray(forces, dtype=float)
    if f.ndim == 2:
        f = f[None]
    r = np.asarray(contact_positions, dtype=float)
    if f.ndim != 3 or r.ndim != 2 or f.shape[1:] != r.shape or r.shape[1] not in (2, 3):
        raise MethodError(
            f"forces of shape {f.shape} do not match contact positions of shape {r.shape}",
            fix="pass forces as (samples, contacts, d) and positions as (contacts, d) with d = 2 or 3.")
    wrench = contacts is not None and not contacts.point_only
    tau = _checked_torques(impl, f, torques, r, contacts) if wrench else None
    if not wrench:
        impl.check(r.shape[0], r.shape[1])
    unknown = set(options) - set(impl.defaults)
    if unknown:
        raise MethodError(f"method '{method}' has no option {', '.join(sorted(unknown))}",
                          fix=f"its options are: {', '.join(impl.defaults) or 'none'}.")
    opts = {**impl.defaults, **options}
    s = f.shape[0]
    valid = np.isfinite(f).all(axis=(1, 2))
    if tau is not None:
        valid &= np.isfinite(tau).all(axis=(1, 2))
    index = valid.nonzero()[0]
    restart = np.ones(index.size, dtype=bool)
    if index.size > 1:
        restart[1:] = index[1:] - index[:-1] > 1
    extra: dict[str, Any] = {}
    if carry is not None:
        if index.size:
            restart[0] = not (carry.follows and index[0] == 0)
        carry.follows = bool(index.size) and index[-1] == s - 1
        if carry.state is None:
            carry.state = impl.new_state()
        if carry.state is not None:
            extra["state"] = carry.state

    out, solve_us = None, None
    if index.size:
        start = time.perf_counter()
        if tau is None:
            out = impl.solve(f[index], r, restart, **extra, **opts)
        else:
            out = impl.solve_wrench(f[index], tau[index], r, contacts, restart, **extra, **opts)
        elapsed_us = (time.perf_counter() - start) * 1e6
        solve_us = out.solve_us if out.solve_us is not None else np.full(index.size, elapsed_us / index.size)
    status = _rows(None if out is None else out.status, index, s, MISSING, object)
    fc = _rows(None if out is None else out.compensating, index, f.shape, np.nan, float)
    tauc = None if tau is None else _rows(None if out is None else out.compensating_torques, index, tau.shape,
                                          np.nan, float)
    iterations = _rows(None if out is None else out.iterations, index, s, 0, np.int64)
    solve_us = _rows(solve_us, index, s, 0.0, float)
    found = {} if out is None else out.diagnostics
    declared = impl.column_defaults
    diagnostics = {name: _rows(found.get(name), index, s, *declared[name]) for name in declared}
    for key, values in found.items():
        if key not in diagnostics:   # kept in memory only: missing by its dtype
            diagnostics[key] = _rows(values, index, s, _missing_of(values.dtype), values.dtype)
    # a solution that is not finite is no solution: the sample failed, the others stand
    finite = np.isfinite(fc).all(axis=(1, 2))
    if tauc is not None:
        finite &= np.isfinite(tauc).all(axis=(1, 2))
    ok = status == OK.value   # the plain string: an enum operand costs numpy a conversion per call
    if not finite.all():
        status[ok & ~finite] = FAILED
        ok &= finite
    failed = ~ok
    if failed.any():    # (a stepping caller's sample is almost always ok: a dozen calls fewer)
        for key, values in diagnostics.items():   # a failed sample certifies nothing
            values[failed] = declared[key][0] if key in declared else _missing_of(values.dtype)
        fc[failed] = np.nan
        if tauc is not None:
            tauc[failed] = np.nan
    fm = f - fc
    if tau is None:
        objective, violation = _squares(f, fc, fm, ok)
        wrenches: dict[str, Any] = {}
    else:
        taum = tau - tauc
        objective, violation = _squares(contacts.metric(f, tau), contacts.metric(fc, tauc),
                                        contacts.metric(fm, taum), ok)
        wrenches = {"torques": tau, "compensating_torques": tauc, "manipulating_torques": taum}
        opts = {**opts, "length_m": contacts.length_m}
    return Decomposition(method=impl.name, forces=f, compensating=fc, manipulating=fm,
                         status=status, objective=objective, bound_violation=violation,
                         iterations=iterations, solve_us=solve_us, diagnostics=diagnostics,
                         options=opts, **wrenches)


def _rows(values: Any, index: np.ndarray, shape: int | tuple[int, ...], fill: Any, dtype: Any) -> np.ndarray:
    """A method's rows (K, ...) for the samples ``index`` as the results' rows ``shape`` (S, ...),
    ``fill`` where the method saw no sample (or where values is None): always a new array."""
    if values is not None and index.size == (shape if isinstance(shape, int) else shape[0]):
        return np.array(values, dtype=dtype)   # every sample decomposed: nothing to fill
    rows = np.full(shape, fill, dtype=dtype)
    if values is not None:
        rows[index] = values
    return rows


def _checked_torques(impl: Method, f: np.ndarray, torques: np.ndarray | None, r: np.ndarray,
                     contacts: Contacts) -> np.ndarray:
    """The torques (S, N, 3) [N m] each contact transmits, after checking that the method takes
    wrenches and that the shapes agree."""
    if not impl.wrenches:
        models = sorted({m for m in contacts.models if m != "point"})
        raise MethodError(f"method '{impl.name}' decomposes point contacts only, and the layout has "
                          f"{' and '.join(models)} contacts",
                          fix="use --method ifdt (certified) or vl for contacts that transmit torques.")
    tau = np.zeros(f.shape[:2] + (3,)) if torques is None else np.asarray(torques, dtype=float)
    if tau.ndim == 2:
        tau = tau[None]
    if tau.shape != f.shape[:2] + (3,) or len(contacts.models) != r.shape[0] or contacts.dims != r.shape[1]:
        raise MethodError(f"torques of shape {tau.shape} or {len(contacts.models)} contact models do not match "
                          f"forces of shape {f.shape}",
                          fix="pass torques as (samples, contacts, 3) [N m] and one contact model per contact.")
    return contacts.transmitted(tau)


def _squares(f: np.ndarray, fc: np.ndarray, fm: np.ndarray, ok: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """|f_c|^2 and max_i |f_c,i|^2 + |f_m,i|^2 - |f_i|^2 per sample [N^2], NaN where not ok.

    Computed on forces divided by a power of two near each sample's largest component (exact),
    then scaled back: beyond ~1e154 N the squares are inf instead of NaN (inf - inf), and the
    user sees no overflow warnings.
    """
    largest = np.abs(f).max(axis=(1, 2))   # NaN where a reading is missing: such rows are not ok
    exponent = np.frexp(largest)[1] - 1             # 2**exponent <= largest < 2**(exponent + 1)
    unit = np.ldexp(1.0, exponent)[:, None, None]
    twice = 2 * exponent
    with np.errstate(over="ignore", invalid="ignore"):
        fs, fcs, fms = f / unit, fc / unit, fm / unit
        square = fcs**2
        objective = np.ldexp(square.sum(axis=(1, 2)), twice)
        violation = np.ldexp((square + fms**2 - fs**2).sum(axis=2).max(axis=1), twice)
    if ok.all():
        return objective, violation
    return np.where(ok, objective, np.nan), np.where(ok, violation, np.nan)


def _missing_of(dtype: np.dtype) -> Any:
    """What an undeclared diagnostic of this dtype holds for samples not decomposed."""
    return {"f": np.nan, "b": False, "i": 0, "u": 0}.get(dtype.kind)
