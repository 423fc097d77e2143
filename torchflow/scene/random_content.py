"""Named settings of the random preset's street content: today's preset ("classic"), every content draw
on ("full"), and the preset's own default ("default", `RandomRanges()`).

The street content of `RandomRanges` (furniture, people, vehicle kinds, parked vehicles, road layouts) is
on by default: "full" is `RandomRanges()` itself, and "classic" is `RandomRanges.classic()`, every content
field at its value of `random_ranges.CLASSIC_CONTENT` (the preset as it was before the content existed).
`CONTENT_RANGES` pairs, per content field, the two: a new content field of `RandomRanges` is a new entry
of `CLASSIC_CONTENT`, so that `torchflow bench dataset --ranges classic,full` and `torchflow sheet
--ranges full` measure and show it.
"""

from __future__ import annotations

from torchflow.errors import UserError
from torchflow.scene.random_ranges import CLASSIC_CONTENT, RandomRanges

__all__ = ["CONTENT_RANGES", "RANGES", "classic_ranges", "full_ranges", "named_ranges"]

CONTENT_RANGES: dict[str, tuple[object, object]] = {
    name: (off, getattr(RandomRanges(), name)) for name, off in CLASSIC_CONTENT.items()
}
"""`RandomRanges` content field -> (its value with the content off, its default: the content on)."""

RANGES = ("default", "classic", "full")
"""The names of `named_ranges`."""


def classic_ranges() -> RandomRanges:
    """`RandomRanges.classic()`: every street-content draw off, the preset before the content existed."""
    return RandomRanges.classic()


def full_ranges() -> RandomRanges:
    """`RandomRanges()`: every street-content draw on, at its default range."""
    return RandomRanges()


def named_ranges(name: str) -> RandomRanges:
    """The `RandomRanges` called `name`, one of `RANGES`: "default" (`RandomRanges()`), "classic"
    (`classic_ranges`) or "full" (`full_ranges`, the same as "default").

    Example:
        >>> named_ranges("full").furniture
        (6, 16)
    """
    if name == "default":
        return RandomRanges()
    if name == "classic":
        return classic_ranges()
    if name == "full":
        return full_ranges()
    raise UserError(f"ranges must be one of {', '.join(RANGES)}, got {name!r}")
