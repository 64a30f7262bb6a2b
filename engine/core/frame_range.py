"""A range of scene frames, first and last both included: checked once, where it is made."""
from __future__ import annotations

from typing import NamedTuple

from .errors import UserError


class _Frames(NamedTuple):
    first: int
    last: int


class FrameRange(_Frames):
    """(first, last) as a tuple, so `first, last = frame_range` reads it; it never ends before it starts."""
    __slots__ = ()

    def __new__(cls, first: int, last: int) -> FrameRange:
        if last < first:
            raise UserError(f"The range {first}-{last} ends before it starts.")
        return super().__new__(cls, int(first), int(last))

    @property
    def n_frames(self) -> int:
        return self.last - self.first + 1

    def intersect(self, window: tuple[int, int] | None, what: str) -> FrameRange:
        """The frames of this range inside `window` (the whole range without one); `what` names
        the window in the message when they do not overlap."""
        if window is None:
            return self
        first, last = max(self.first, window[0]), min(self.last, window[1])
        if last < first:
            raise UserError(f"The {what} {window[0]}-{window[1]} does not overlap the clip's frames "
                            f"{self.first}-{self.last}.")
        return FrameRange(first, last)
