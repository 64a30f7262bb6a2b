"""A long job (generation, fine-tuning) as a generator of small steps, so one code path serves
both a script that runs it to the end and a modal operator that runs a slice per timer tick."""
import math
import time


class SteppedSession:
    """Subclasses set `self._steps` (a generator: each `next` does one small piece of work and
    updates `fraction` and `status`) and define `done`."""

    fraction = 0.0
    status = ""

    @property
    def done(self) -> bool:
        raise NotImplementedError

    def advance(self, budget_s: float = math.inf) -> bool:
        """Run steps for about `budget_s` seconds (at least one); True once the job is done."""
        deadline = time.perf_counter() + budget_s
        while not self.done:
            try:
                next(self._steps)
            except StopIteration:
                break
            if time.perf_counter() >= deadline:
                break
        return self.done
