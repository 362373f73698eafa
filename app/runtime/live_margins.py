"""The live margins: the on-screen preset's margins (handeye_core/margins.py), recomputed in the
background after every change, in a worker process of its own.

The machinery is the live robustness map's (app/runtime/robust_map.py: one long-lived spawned
child, a debounce, a newer change stopping the current search at its next progress poll, a result
shown only if it is of the newest request); only what the child computes differs:
:func:`compute_margins`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from handeye_core.margins import MarginSpec
from handeye_core.params import Preset

from app.runtime.robust_map import LiveMap


@dataclass(frozen=True)
class MarginsRequest:
    """One search: ``preset`` (its runs already of the length wanted) under ``spec``."""

    id: int
    preset: Preset
    spec: MarginSpec
    max_steps: float


@dataclass
class MarginsResult:
    """A finished search: the JSON of :class:`~handeye_core.margins.MarginResult` (``margins``),
    or the one line saying why there are none (``problem``: the preset does not hold the rule),
    and how long it took."""

    id: int
    margins: dict[str, Any] = field(default_factory=dict)
    problem: str = ""
    length_s: float = 0.0  # the length of the search's runs, s
    compute_s: float = 0.0
    cpu_s: float = 0.0  # CPU seconds of the worker for it (the wall time on an idle core)
    submitted_at: float = 0.0  # time.monotonic() of its submit (in this process)
    shown_at: float = 0.0


def compute_margins(req: MarginsRequest,
                    stop: Callable[[], bool] = lambda: False) -> MarginsResult | None:
    """The margins of ``req`` (None when ``stop()`` turned True before the search ended)."""
    from handeye_core.errors import PresetError
    from handeye_core.margins import search

    t0, c0 = time.perf_counter(), time.process_time()
    length = req.preset.scenario.duration_s
    try:
        result = search(req.preset, req.spec, "margins", req.max_steps,
                        progress=lambda _f: stop())
    except PresetError as exc:  # the preset does not hold the rule (or cannot be searched)
        return MarginsResult(req.id, problem="; ".join(exc.problems), length_s=length,
                             compute_s=time.perf_counter() - t0,
                             cpu_s=time.process_time() - c0)
    if result.stopped:
        return None
    return MarginsResult(req.id, result.to_dict(), length_s=length,
                         compute_s=time.perf_counter() - t0, cpu_s=time.process_time() - c0)


@dataclass(frozen=True)
class CertificateRequest:
    """The slower analysis beside the margins: the stability certificate of ``preset`` at error
    range ``e_px``, and for the LADRC the margins of ``short`` (the search's runs) with the other
    observer discretisation."""

    id: int
    preset: Preset
    short: Preset
    spec: MarginSpec
    e_px: float
    max_steps: float


@dataclass
class CertificateResult:
    """The certificate's JSON (handeye_core.certificate.Certificate.to_dict), the LADRC's margins
    per discretisation not the preset's own (name -> the margins' JSON, or the one line why
    not), and how long it all took."""

    id: int
    certificate: dict[str, Any] = field(default_factory=dict)
    other: dict[str, Any] = field(default_factory=dict)
    compute_s: float = 0.0
    submitted_at: float = 0.0
    shown_at: float = 0.0


def compute_certificate(req: CertificateRequest,
                        stop: Callable[[], bool] = lambda: False) -> CertificateResult | None:
    """The certificate and the other discretisations' margins of ``req`` (None when ``stop()``
    turned True during a search)."""
    from handeye_core.certificate import DISCRETISATIONS, certify
    from handeye_core.errors import PresetError
    from handeye_core.margins import search
    from handeye_core.sweep import with_values

    t0 = time.perf_counter()
    other: dict[str, Any] = {}
    if req.preset.controller.kind == "ladrc":
        own = req.preset.controller.ladrc.discretisation
        for d in DISCRETISATIONS:
            if d == own:
                continue
            try:
                r = search(with_values(req.short, {"controller.ladrc.discretisation": d},
                                       "margins"), req.spec, "margins", req.max_steps,
                           progress=lambda _f: stop())
            except PresetError as exc:
                other[d] = "; ".join(exc.problems)
                continue
            if r.stopped:
                return None
            other[d] = r.to_dict()
    cert = certify(req.preset, req.e_px).to_dict()
    return CertificateResult(req.id, cert, other, time.perf_counter() - t0)


class LiveCertificate(LiveMap):
    """A second worker beside the live margins' (so that the margins are not held up): the
    certificate and the LADRC's other observer, :func:`compute_certificate`."""

    def __init__(self, on_result: Callable[[CertificateResult], None],
                 on_error: Callable[[str], None], **kwargs: Any):
        super().__init__(on_result, on_error, compute=compute_certificate,  # type: ignore
                         name="handeye-certificate", what="the certificate", **kwargs)

    def submit_certificate(self, preset: Preset, short: Preset, spec: MarginSpec, e_px: float,
                           max_steps: float) -> int:
        key = (preset, short, spec, float(e_px), float(max_steps))
        return self.submit_request(key, lambda rid: CertificateRequest(rid, *key))


class LiveMargins(LiveMap):
    """The worker of the live margins: :class:`LiveMap`'s, computing :func:`compute_margins`."""

    def __init__(self, on_result: Callable[[MarginsResult], None],
                 on_error: Callable[[str], None], **kwargs: Any):
        super().__init__(on_result, on_error, compute=compute_margins,  # type: ignore[arg-type]
                         name="handeye-margins", what="the margins", **kwargs)

    def submit_margins(self, preset: Preset, spec: MarginSpec, max_steps: float) -> int:
        """Ask for the margins of ``preset`` (returns at once); the request id."""
        key = (preset, spec, float(max_steps))
        return self.submit_request(key, lambda rid: MarginsRequest(rid, *key))


__all__ = ["CertificateRequest", "CertificateResult", "LiveCertificate", "LiveMargins",
           "MarginsRequest", "MarginsResult", "compute_certificate", "compute_margins"]
