"""Named settings of the random preset's street content: today's preset ("classic"), every content draw
on ("full"), and the preset's own default ("default", `RandomRanges()`).

The street content of `RandomRanges` (furniture today; people, vehicle kinds, parked vehicles and road
layouts as they come) defaults to off, so that `RandomRanges()` draws the scenes it always drew.
`CONTENT_RANGES` holds, in one place, each content field's off value and the range it draws from when
the content is on: "classic" is `RandomRanges` with every content field off (the preset as it was before
the content existed, whatever the defaults become), "full" with every one on. A new content field of
`RandomRanges` is a new row here, so that `torchflow bench dataset --ranges classic,full` and
`torchflow sheet --ranges full` measure and show it.
"""

from __future__ import annotations

from dataclasses import fields

from torchflow.errors import UserError
from torchflow.scene.random_furniture import MAX_FURNITURE
from torchflow.scene.random_scenes import RandomRanges

__all__ = ["CONTENT_RANGES", "RANGES", "classic_ranges", "full_ranges", "named_ranges"]

CONTENT_RANGES: dict[str, tuple[object, object]] = {
    "furniture": ((0, 0), (8, MAX_FURNITURE)),
}
"""`RandomRanges` content field -> (its value with the content off, its range with the content on)."""

RANGES = ("default", "classic", "full")
"""The names of `named_ranges`."""


def _with_content(slot: int) -> RandomRanges:
    known = {f.name for f in fields(RandomRanges)}
    unknown = sorted(set(CONTENT_RANGES) - known)
    if unknown:
        raise UserError(f"CONTENT_RANGES names {', '.join(unknown)}, which are not RandomRanges fields")
    return RandomRanges(**{name: values[slot] for name, values in CONTENT_RANGES.items()})


def classic_ranges() -> RandomRanges:
    """`RandomRanges()` with every street-content draw of `CONTENT_RANGES` off: the preset before the
    content existed."""
    return _with_content(0)


def full_ranges() -> RandomRanges:
    """`RandomRanges()` with every street-content draw of `CONTENT_RANGES` on, at its range."""
    return _with_content(1)


def named_ranges(name: str) -> RandomRanges:
    """The `RandomRanges` called `name`, one of `RANGES`: "default" (`RandomRanges()`), "classic"
    (`classic_ranges`) or "full" (`full_ranges`).

    Example:
        >>> named_ranges("full").furniture
        (8, 24)
    """
    if name == "default":
        return RandomRanges()
    if name == "classic":
        return classic_ranges()
    if name == "full":
        return full_ranges()
    raise UserError(f"ranges must be one of {', '.join(RANGES)}, got {name!r}")
