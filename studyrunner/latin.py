"""Counterbalancing: Williams balanced Latin squares and the OrderSpec expansion.

The paper pseudo-randomises the order of models and frequencies (Section IV-A)
and of the static and dynamic conditions after the no-control baseline
(Section V-A). :func:`order_items` turns an
:class:`~data_schema.protocol.OrderSpec` into the executed sequence of
``(item, repetition)`` pairs; :func:`balanced_latin_square` gives the
counterbalanced rows used by ``mode: latin_square``.
"""
from __future__ import annotations

__all__ = ["balanced_latin_square", "latin_square_row", "order_items"]

from collections.abc import Callable, Sequence
from typing import TypeVar

import numpy as np

from data_schema.protocol import OrderSpec

from .errors import PlanError

T = TypeVar("T")


def balanced_latin_square(n: int) -> list[list[int]]:
    """Williams design for ``n`` items: each row is an order of ``0..n-1``.

    Every item takes every position equally often over the rows, and every
    ordered pair of distinct items is adjacent (``a`` right before ``b``)
    equally often: once for even ``n`` (``n`` rows); for odd ``n`` the ``n``
    rows are followed by their reverses (``2n`` rows) and each pair is adjacent
    twice. ``n = 1`` gives the single row ``[0]``.

    Reference: E. J. Williams (1949), "Experimental designs balanced for the
    estimation of residual effects of treatments", Aust. J. Sci. Res. A 2(2).

    >>> balanced_latin_square(4)
    [[0, 1, 3, 2], [1, 2, 0, 3], [2, 3, 1, 0], [3, 0, 2, 1]]
    """
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise PlanError(f"a Latin square needs a positive whole number of items, got {n!r}")
    if n == 1:
        return [[0]]
    # First row 0, 1, n-1, 2, n-2, ...; row i adds i (mod n) to every entry.
    first: list[int] = [0]
    low, high = 1, n - 1
    while len(first) < n:
        first.append(low)
        low += 1
        if len(first) < n:
            first.append(high)
            high -= 1
    rows = [[(x + i) % n for x in first] for i in range(n)]
    if n % 2:
        rows += [row[::-1] for row in rows]
    return rows


def latin_square_row(n: int, enrolment: int, offset: int = 0) -> list[int]:
    """Row ``(enrolment - 1 + offset) mod rows`` of :func:`balanced_latin_square`."""
    rows = balanced_latin_square(n)
    return rows[(enrolment - 1 + offset) % len(rows)]


def order_items(
    items: Sequence[T],
    spec: OrderSpec,
    rng: np.random.Generator,
    *,
    rounds: int = 1,
    enrolment: int | None = None,
    row_offset: int = 0,
    matches: Callable[[str, T], bool] | None = None,
    avoid_immediate_repeat: bool = False,
) -> list[tuple[T, int]]:
    """Executed order of ``items`` under ``spec``, each ``rounds`` times.

    Returns ``(item, repetition)`` pairs, repetition 1..``rounds``. ``first``
    items (in their written order) come before the ordered rest and ``last``
    items after it; names in ``first``/``last`` that match no item are skipped
    (an extra condition that runs at another speed only). ``matches(name,
    item)`` decides whether a name refers to an item (default: equality).

    ``mode``: ``fixed`` keeps the written order, ``shuffled`` draws a
    permutation from ``rng`` (a fresh one for every round when interleaved),
    ``latin_square`` uses row ``(enrolment - 1 + row_offset + round) mod rows``
    of the Williams square of the rest (``round`` is 0 when blocked).
    ``repetitions``: ``blocked`` runs all repetitions of one item in a row;
    ``interleaved`` runs one round of every item, then the next round. With
    ``avoid_immediate_repeat`` (used for reaching targets) a shuffled round
    never starts with the item that ended the previous round: it is swapped
    with a randomly drawn other item of the round (rounds of more than one
    item, no ``first``/``last``).
    """
    if rounds < 1:
        raise PlanError(f"rounds must be at least 1, got {rounds}")
    same = matches or (lambda name, item: name == item)
    index = list(range(len(items)))
    head = _named(spec.first, items, same)
    tail = [i for i in _named(spec.last, items, same) if i not in head]
    rest = [i for i in index if i not in head and i not in tail]
    if spec.mode == "latin_square" and rest and enrolment is None:
        raise PlanError(
            "latin_square ordering needs the participant's enrolment number "
            "(pass --enrolment N or use a participant id ending in digits, e.g. P07)"
        )
    start_row = 0 if enrolment is None else enrolment - 1

    def rest_order(round_index: int) -> list[int]:
        if spec.mode == "shuffled":
            return [rest[k] for k in rng.permutation(len(rest))]
        if spec.mode == "latin_square" and rest:
            row = latin_square_row(len(rest), start_row + 1, row_offset + round_index)
            return [rest[k] for k in row]
        return list(rest)

    if spec.repetitions == "blocked":
        sequence = head + rest_order(0) + tail
        return [(items[i], r) for i in sequence for r in range(1, rounds + 1)]
    out: list[tuple[T, int]] = []
    previous: int | None = None
    for r in range(rounds):
        this_round = head + rest_order(r) + tail
        repeat = this_round[0] == previous and len(this_round) > 1 and not head and not tail
        if avoid_immediate_repeat and spec.mode == "shuffled" and repeat:
            swap = 1 + int(rng.integers(len(this_round) - 1))
            this_round[0], this_round[swap] = this_round[swap], this_round[0]
        out.extend((items[i], r + 1) for i in this_round)
        previous = this_round[-1]
    return out


def _named(names: Sequence[str], items: Sequence[T], same: Callable[[str, T], bool]) -> list[int]:
    picked: list[int] = []
    for name in names:
        for i, item in enumerate(items):
            if i not in picked and same(name, item):
                picked.append(i)
    return picked
