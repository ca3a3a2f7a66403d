"""The real-time server: the World on the wall clock, the chassis on a pty, the GNSS on another.

Each tick (``server.tick_rate``, absolute deadlines, see :mod:`emulator.pacing`): take what the host
sent from the chassis link, pass it through the wire faults to the World, advance the World by the
wall time elapsed, and send what became due. After a stall the World integrates the whole gap at
once (up to ``max_stall``), and of the telemetry that piled up only the newest of each kind is sent,
so the host never sees a burst; the coalesced messages are counted.

The chassis link is ``protocols.link.serve_pty``: COBS-framed serial, or for ``can`` the device side
of an slcan USB-CAN adapter that python-can's ``slcan`` interface opens; ``socketcand`` serves the
bus on 127.0.0.1 for python-can's ``socketcand`` interface (``serve_socketcand``). Host frames pass through
the wire faults (lost, damaged: re-decoded so the E2E CRC rejects them, delayed) before the World
sees them; a drive command whose E2E verdict is not fresh does not feed the watchdog.

With ``[emulator.firmware] key_file`` set the chassis link verifies every host frame (SPEC.md 4.3):
unsigned, unknown-key, badly signed and replayed frames are dropped by the link, counted in its
``rejected`` counters and in the summary (``auth_<verdict>``), and latch the AUTH fault bit.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from emulator.config import EmulatorConfig, FaultConfig
from emulator.errors import EmulatorError
from emulator.faults import DelayLine, WireFaults
from emulator.firmware import Schedule
from emulator.pacing import Pacer, PacerStats
from emulator.truth import TruthRecorder
from emulator.world import World
from protocols import codec
from protocols.configfile import to_dict
from protocols.e2e import COUNTER_MODULO
from protocols.errors import FrameError, ProtocolError
from protocols.framing import encode_frame
from protocols.link import (
    BytePty,
    Link,
    LinkConfig,
    PtyServer,
    Received,
    SocketcandServer,
    serve_pty,
    serve_pty_bytes,
    serve_socketcand,
)
from protocols.link.stream_link import SlcanDeviceLink
from protocols.messages import Imu, Message, Status, WheelOdometry
from protocols.signing import CAN_TAG_LENGTH, TAG_LENGTH, TIMESTAMP_UNITS_PER_SECOND, SigningKey, Verifier

log = logging.getLogger(__name__)

LinkKind = Literal["serial", "can", "socketcand"]


def make_verifier(config: EmulatorConfig, link: LinkKind) -> Verifier | None:
    """The chassis' verifier of ``[emulator.firmware] key_file`` (None: unsigned link).

    The firmware has no wall clock: the replay window runs from the newest accepted timestamp. The
    verifier outlives a firmware restart (a real chassis persists its last timestamp, MAVLink style).
    Raises EmulatorError with one line when the key file is refused.
    """
    fw = config.firmware
    if not fw.key_file:
        return None
    try:
        key = SigningKey.from_file(fw.key_file)
    except ProtocolError as err:
        raise EmulatorError(f"emulator.firmware.key_file: {err}") from err
    window = round(fw.auth_window * TIMESTAMP_UNITS_PER_SECOND)  # [10 us]
    return Verifier(
        {fw.key_id: key}, window=window, tag_length=TAG_LENGTH if link == "serial" else CAN_TAG_LENGTH
    )


#: telemetry of which only the newest is sent when several became due in one tick
_COALESCED = (WheelOdometry, Imu, Status)


def coalesce(outputs: list[Message | bytes]) -> tuple[list[Message | bytes], int]:
    """Keep the newest of each telemetry kind and of the GNSS epochs (other messages all, in
    order); return the kept outputs and how many were left out."""
    newest: dict[type, int] = {}
    for i, out in enumerate(outputs):
        kind = type(out)
        if kind is bytes or kind in _COALESCED:
            newest[kind] = i
    kept = [
        out
        for i, out in enumerate(outputs)
        if not (type(out) is bytes or type(out) in _COALESCED) or newest[type(out)] == i
    ]
    return kept, len(outputs) - len(kept)


@dataclass(frozen=True, slots=True)
class ServerSummary:
    """What a run did: emulator time [s], pacing, and counts by name."""

    t: float
    pacing: PacerStats
    counts: dict[str, int]

    def line(self) -> str:
        p = self.pacing
        counts = " ".join(f"{k}={v}" for k, v in sorted(self.counts.items()) if v)
        return (
            f"emulator: ran {self.t:.1f} s, {p.ticks} ticks, {p.stalls} stalls "
            f"(worst {p.max_late * 1e3:.0f} ms late, {p.skipped} ticks skipped) {counts}"
        )


class EmulatorServer:
    """Owns the World, the pty ports and the optional truth file; :meth:`run` serves in real time."""

    def __init__(
        self, config: EmulatorConfig, link: LinkKind = "serial", *, truth_path: str | Path | None = None
    ) -> None:
        if link not in ("serial", "can", "socketcand"):
            raise EmulatorError(f"unknown link {link!r} (expected 'serial', 'can' or 'socketcand')")
        if link == "socketcand" and config.faults.corrupt_rate:
            raise EmulatorError(
                "corrupt_rate: damaged frames need a pty link (serial or can), not socketcand"
            )
        self.config = config
        self.kind = link
        self.world = World(config)
        self.counts: Counter[str] = Counter()
        wire_seed = np.random.SeedSequence([config.seed, 1])
        self.faults = WireFaults(config.faults, np.random.default_rng(wire_seed))
        self._rx_delay: DelayLine[Received] = DelayLine()
        self._tx_delay: DelayLine[tuple[Message, int]] = DelayLine()
        self._tx_counters: Counter[type] = Counter()  # rolling counters when the server frames itself
        # the server frames telemetry itself when frames must be lost, damaged or delayed on the
        # wire, or when a restart must reset the rolling counters (the link keeps its own)
        self._self_framed = link != "socketcand" and (
            self.faults.active or config.faults.reboot_at is not None
        )
        # [s] emulator time the fault times count from: 0, or (times_from = "host") the host's first
        # frame, None until it came (the timed faults are off until then)
        self.faults_t0: float | None = 0.0
        if config.faults.times_from == "host":
            self.faults_t0 = None
            self._set_faults(config.faults.untimed())
        self._reboots = 0
        link_config = LinkConfig(write_timeout=config.server.write_timeout)
        self._truth: TruthRecorder | None = None
        self.gnss: BytePty | None = None
        self.verifier = make_verifier(config, link)
        self._auth_rejected = 0  # verifier rejections already reported to the firmware
        try:
            if link == "socketcand":
                bus = serve_socketcand(config=link_config, verifier=self.verifier)
                self.chassis: SocketcandServer | PtyServer = bus
                self.link: Link = bus
            else:
                pty = serve_pty(
                    "serial" if link == "serial" else "slcan", config=link_config, verifier=self.verifier
                )
                self.chassis = pty
                self.link = pty.link
            self.gnss = serve_pty_bytes(write_timeout=config.server.write_timeout)
            if truth_path is not None:
                self._truth = TruthRecorder(
                    truth_path,
                    flush_interval=config.truth.flush_interval,
                    metadata={"config": json.dumps(to_dict(config))},
                )
        except ProtocolError as err:
            self.close()
            raise EmulatorError(f"cannot serve the emulator's ports: {err}") from err
        except BaseException:
            self.close()
            raise
        self._truth_schedule = Schedule(config.truth.rate)
        self._ticks = 0

    def port_lines(self) -> list[str]:
        """One line per port, as printed for the host: where to connect."""
        assert self.gnss is not None  # set in __init__ (which closes and raises when it is not)
        chassis = (
            f"chassis serial: {self.chassis.path}"
            if isinstance(self.chassis, PtyServer) and self.kind == "serial"
            else f"chassis can: {self.chassis.port_string}"
        )
        return [chassis, f"gnss serial: {self.gnss.path}"]

    # -- the tick --------------------------------------------------------------------------------

    def _receive(self, t: float, t_now: float) -> None:
        """Host frames in. With a latency each is held from ``t_now`` [s], the tick's time (the
        latest it can have arrived, so it is never held less than the latency), until it is due by
        ``t`` [s], the start of the step it then acts in: held the latency plus under one tick."""
        received = self.link.poll()
        if received and self.faults_t0 is None:  # times_from = "host": the fault times start now
            self.faults_t0 = t_now
            self._set_faults(self.config.faults.shifted(t_now))
            log.info("faults: times count from the host's first frame, at emulator t = %.3f s", t_now)
        faulty = self.faults.active
        if self.verifier is not None and self.verifier.rejected != self._auth_rejected:
            rejected = self.verifier.rejected  # an int the link's reader thread advances
            self.world.firmware.auth_failed(rejected - self._auth_rejected)
            self._auth_rejected = rejected
        for r in received:
            if not faulty:
                self.world.receive(r.message, r.counter, r.verdict.fresh)
                continue
            if self.faults.passes_host(t_now, r.message):
                self._rx_delay.push(t_now + self.config.faults.latency, r)
        for r in self._rx_delay.pop_due(t):
            message = r.message
            data = self.faults.corrupt(r.data)
            if data != r.data:
                try:
                    message, _ = codec.decode(r.can_id, data)
                except FrameError as err:  # what the firmware's CRC check does with a hit frame
                    self.counts[f"rx_rejected_{err.reason}"] += 1
                    continue
            self.world.receive(message, r.counter, r.verdict.fresh)

    def _set_faults(self, faults: FaultConfig) -> None:
        self.faults.config = faults
        self.world.set_faults(faults)

    def _send(self, t: float, outputs: list[Message | bytes]) -> None:
        self_framed = self._self_framed
        gnss = self.gnss
        assert gnss is not None  # set in __init__
        reboots = self.world.firmware.counts["reboots"]
        if reboots != self._reboots:  # the firmware restarted: its rolling counters start again
            self._reboots = reboots
            self._tx_counters.clear()
        for out in outputs:
            if isinstance(out, bytes):
                gnss.write(out)
            elif self_framed:
                counter = self._next_counter(type(out))  # a frame lost on the wire still used its counter
                if self.faults.passes(t):
                    self._tx_delay.push(t + self.config.faults.latency, (out, counter))
            elif not self.faults.active:
                self.link.send(out)
            elif self.faults.passes(t):  # socketcand: lost and delayed, through the link's counters
                self._tx_delay.push(t + self.config.faults.latency, (out, -1))
        for message, counter in self._tx_delay.pop_due(t):
            if counter < 0:
                self.link.send(message)
            else:
                self._inject(message, counter)

    def _next_counter(self, kind: type) -> int:
        counter = self._tx_counters[kind]
        self._tx_counters[kind] = (counter + 1) % COUNTER_MODULO
        return counter

    def _inject(self, message: Message, counter: int) -> None:
        """Put one frame on the line past the link, damaged when the corruption draw hits it.

        With wire faults on, the server frames telemetry itself so that lost frames still use up
        their rolling counter (the host sees the gap). Serial: bits are flipped in the framed wire
        bytes. CAN: in the payload (a CAN bus's own CRC rejects line errors, so what reaches a host
        damaged is a payload the E2E CRC must catch).
        """
        can_id, data = codec.encode(message, counter)
        if self.kind == "serial":
            wire = self.faults.corrupt(encode_frame(can_id, data))
        else:
            assert isinstance(self.link, SlcanDeviceLink)  # self-framed CAN: the slcan pty (not socketcand)
            device = self.link.device
            if not device.is_open:  # no host on the bus: a real adapter has nowhere to put it
                self.counts["tx_bus_closed"] += 1
                return
            wire = device.format_frame(can_id, self.faults.corrupt(data), time.monotonic())
        self.counts["frames_injected"] += 1
        assert isinstance(self.chassis, PtyServer)  # self-framed: only the pty servers frame by themselves
        if self.chassis.inject(wire) < len(wire):
            self.counts["tx_short_writes"] += 1

    def tick(self, dt: float) -> None:
        """One tick: host messages in, World advanced by ``dt`` [s], due outputs out."""
        world = self.world
        self._receive(world.t, world.t + dt)
        world.step(dt)
        outputs, left_out = coalesce(world.outputs())
        self.counts["coalesced"] += left_out
        self._send(world.t, outputs)
        if self._truth is not None and self._truth_schedule.due(world.t):
            self._truth.record(time.monotonic_ns(), world.truth)
        self._ticks += 1
        if self._ticks % 50 == 0:  # what a host writes to the receiver (RTCM, config): read, unused
            assert self.gnss is not None  # set in __init__
            self.counts["gnss_bytes_in"] += len(self.gnss.read_available())

    def run(self, duration: float | None = None, stop: threading.Event | None = None) -> ServerSummary:
        """Serve until ``duration`` [s] of emulator time has passed or ``stop`` is set."""
        stop = stop or threading.Event()
        max_stall = self.config.server.max_stall
        pacer = Pacer(self.config.server.tick_rate)
        last = pacer.start
        while not stop.is_set() and (duration is None or self.world.t < duration):
            now = pacer.wait()
            elapsed = now - last
            last = now
            if elapsed > max_stall:
                self.counts["clock_slips"] += 1
                elapsed = max_stall
            self.tick(elapsed)
        return self.summary(pacer.stats)

    def summary(self, pacing: PacerStats) -> ServerSummary:
        counts = dict(self.counts)
        link = self.link.counters
        counts.update(
            frames_in=link.frames_in,
            frames_out=link.frames_out,
            rejected=link.rejected_total,
            tx_dropped=link.tx_dropped_total,
        )
        counts.update({f"fault_{k}": v for k, v in self.faults.counts.items()})
        counts.update({f"firmware_{k}": v for k, v in self.world.firmware.counts.items()})
        if self.config.faults.times_from == "host" and self.faults_t0 is not None:
            counts["faults_t0_ms"] = round(self.faults_t0 * 1e3)  # the host's first frame [ms]
        if self.world.gnss.dropped_epochs:  # (baud > 0: epochs due while the line was still busy)
            counts["gnss_dropped_epochs"] = self.world.gnss.dropped_epochs
        if self.verifier is not None:
            counts.update({f"auth_{k}": v for k, v in self.verifier.counts.items()})
        return ServerSummary(self.world.t, pacing, counts)

    def close(self) -> None:
        """Close the truth file and the ports (safe after a partial start, safe twice)."""
        truth, self._truth = self._truth, None
        if truth is not None:
            truth.close()
        for port in (getattr(self, "chassis", None), self.gnss):
            if port is not None:
                port.close()

    def __enter__(self) -> EmulatorServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
