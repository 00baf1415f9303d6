"""An LSL stream (pylsl, the live extra) found by name: `--source lsl:NAME`.

Its channels are the pads' readings in layout order: for each pad fx, fy, fz [N, the pad's frame],
then tx, ty, tz [N m] where its contact model transmits a torque (:func:`check_channels`), or 6
channels for every pad (a point contact's torque unused); its timestamps are the samples' times
(seconds on the sender's LSL clock, as sent: no clock correction or smoothing).
"""

from __future__ import annotations

import math
import time
from itertools import accumulate

from ..errors import InputError
from ..layout import Layout
from . import needs
from .messages import BadMessage, Reading

#: how long to look for the stream by name [s]
RESOLVE_S = 10.0
#: samples the inlet buffers while the solver is busy [s of the stream]
BUFFER_S = 60


class LslSource:
    """An inlet on the first LSL stream of that name."""

    def __init__(self, address: str, layout: Layout):
        self.name = address
        self.description = f"LSL stream {address}"
        self.pad_ids = layout.pad_ids
        self.layout = layout
        self._inlet = None

    def open(self) -> None:
        pylsl = needs("pylsl", "pylsl", "lsl")
        found = pylsl.resolve_byprop("name", self.name, 1, RESOLVE_S)
        if not found:
            raise InputError(f"no LSL stream named '{self.name}' found in {RESOLVE_S:g} s", source="--source",
                             fix="start the stream first, and check its name (e.g. with LabRecorder).")
        info = found[0]
        widths = check_channels(self.name, info.channel_count(), self.layout)
        # each pad's slice of a sample: where it starts, and the values it uses (3, or 6 with its torque)
        starts = [0, *accumulate(widths)][:-1]
        self._slices = [(start, start + (6 if pad.reads_torque else 3)) for start, pad in zip(starts, self.layout.pads)]
        self._inlet = pylsl.StreamInlet(info, max_buflen=BUFFER_S, processing_flags=0)
        self._inlet.open_stream(RESOLVE_S)

    def read(self, timeout: float) -> list[Reading | BadMessage]:
        samples, stamps = self._inlet.pull_chunk(timeout=timeout)
        arrival = time.perf_counter()
        out: list[Reading | BadMessage] = []
        for values, stamp in zip(samples, stamps):
            t_ns = int(round(stamp * 1e9))
            for pad, (start, end) in zip(self.pad_ids, self._slices):
                reading = tuple(values[start:end])
                if all(math.isfinite(v) for v in reading):
                    out.append(Reading(pad, t_ns, reading, arrival))
                else:
                    out.append(BadMessage("not finite", f"pad {pad} at {t_ns} ns: {reading}"))
        return out

    def close(self) -> None:
        if self._inlet is not None:
            self._inlet.close_stream()


def check_channels(name: str, channels: int, layout: Layout) -> list[int]:
    """The channels of each pad in an LSL sample of ``channels`` values: 3 per point pad and 6
    per pad whose contact transmits a torque (in layout order), or 6 for every pad. InputError
    saying what to publish otherwise (naming the pads that need torques)."""
    pads = layout.pads
    mixed = [6 if p.reads_torque else 3 for p in pads]
    if channels == sum(mixed):
        return mixed
    if channels == 6 * len(pads):
        return [6] * len(pads)
    torques = [p for p in pads if p.reads_torque]
    if torques and channels == 3 * len(pads):
        named = ", ".join(f"pad {p.id} ({p.contact})" for p in torques)
        raise InputError(f"the LSL stream '{name}' has 3 channels per pad, no torques; the layout's {named} "
                         "transmit a torque", source="--source",
                         fix=f"publish tx, ty, tz after the force of {named} ({sum(mixed)} channels), or make "
                             "those contacts point contacts in the layout.")
    layout_of = " + ".join(map(str, mixed))
    raise InputError(f"the LSL stream '{name}' has {channels} channels; the layout has {len(pads)} pads",
                     source="--source", fix=f"publish each pad's fx, fy, fz (and tx, ty, tz where its contact "
                                            f"transmits a torque): {layout_of} = {sum(mixed)} channels, or 6 per "
                                            f"pad ({6 * len(pads)}), in the layout's pad order.")
