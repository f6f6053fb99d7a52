"""The communication channel: per-message delay and fate (delivered or lost).

Section 3 of the paper: tau = tau_c + bits / rate, where the channel estimate
tau_c is due once per event (requests, the first data of an event, NACKs) and a
retransmission or acknowledgement costs only bits / rate. Losses come from the
spec's explicit rules and/or a seeded random draw; with delta_max >= 1 the random
draw never loses more than delta_max consecutive messages in one direction
(Assumption 3). A scripted channel replays recorded fates exactly.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .spec import LossRule, NetworkSpec

__all__ = ["Message", "Fate", "Channel", "SpecChannel", "ScriptedChannel"]


@dataclass
class Message:
    kind: str  # request | data | ack | nack
    direction: str  # "FL" or "LF"
    sent_s: float
    seq: int
    estimate: bool  # a channel estimate (tau_c) is part of this transmission
    retransmission: bool = False
    payload: dict[str, Any] = field(default_factory=dict)
    distance_m: float = float("nan")  # between the vehicles when sent (radio channels use it)


@dataclass(frozen=True)
class Fate:
    delivered: bool
    delay_s: float


class Channel:
    """Interface: decide each message's fate when it is sent."""

    def fate(self, msg: Message) -> Fate:
        raise NotImplementedError


class SpecChannel(Channel):
    def __init__(self, net: NetworkSpec) -> None:
        self.net = net
        self.rng = np.random.default_rng(net.seed)
        self._rule_counts = [0] * len(net.losses)
        self._run = {"FL": 0, "LF": 0}

    def _explicit_loss(self, msg: Message) -> bool:
        lost = False
        for i, rule in enumerate(self.net.losses):
            if _matches(rule, msg):
                self._rule_counts[i] += 1
                if rule.nth is None or rule.nth == self._rule_counts[i]:
                    lost = True
        return lost

    def fate(self, msg: Message) -> Fate:
        net = self.net
        delay = net.nominal_delay_s(msg.kind, msg.estimate and not msg.retransmission)
        if net.jitter_s > 0:
            delay += float(self.rng.uniform(0.0, net.jitter_s))
        lost = self._explicit_loss(msg)
        if not lost and net.loss_probability > 0:
            draw = bool(self.rng.random() < net.loss_probability)
            if draw and (net.delta_max == 0 or self._run[msg.direction] < net.delta_max):
                lost = True
        self._run[msg.direction] = self._run[msg.direction] + 1 if lost else 0
        return Fate(not lost, delay)


def _matches(rule: LossRule, msg: Message) -> bool:
    return ((rule.kind is None or rule.kind == msg.kind)
            and (rule.direction is None or rule.direction == msg.direction)
            and rule.sent_after_s <= msg.sent_s <= rule.sent_before_s)


class ScriptedChannel(Channel):
    """Fates given in order of sending; past the script, the fallback channel decides."""

    def __init__(self, fates: list[Fate], fallback: Channel) -> None:
        self.fates = list(fates)
        self.fallback = fallback
        self.used = 0

    def fate(self, msg: Message) -> Fate:
        if self.used < len(self.fates):
            f = self.fates[self.used]
            self.used += 1
            return f
        return self.fallback.fate(msg)
