"""The ES-DRL supervisor: the switch beta_t between the RL policy and bounded ES.

The paper's supervisor (eq. beta_switch) hands over once, at the first contact (push) or
grasp (pick-and-place) t_c, and never back. The re-acquiring supervisor is the paper's
future work: it returns to RL when the contact signal has been absent for more than
``reacquire_after`` consecutive steps (contact flickers from step to step while pushing,
so a single missing step must not count), and hands over to ES again, re-warm-started, at
the next contact. It only decides beta; the actions are the controllers' business.
"""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["Supervisor", "beta_switch", "reacquire_switch"]


def beta_switch(t: int, t_c: int | None) -> int:
    """Eq. (beta_switch): ``beta_t = 1`` (RL) for ``t < t_c``, ``0`` (ES) for ``t >= t_c``.

    ``t_c is None`` means no contact yet (``t_c = +inf``).

    >>> [beta_switch(t, 2) for t in range(4)], beta_switch(5, None)
    ([1, 1, 0, 0], 1)
    """
    return 1 if t_c is None or t < t_c else 0


def reacquire_switch(beta: int, signal: bool, lost: int, reacquire_after: int) -> tuple[int, int]:
    """One step of the re-acquiring switch: ``(beta_t, lost_t)`` from ``beta_{t-1}``.

    In RL mode (beta = 1) the first step with the contact signal hands over to ES (beta = 0).
    In ES mode ``lost`` counts consecutive steps without the signal; once it exceeds
    ``reacquire_after`` the supervisor returns to RL.

    >>> reacquire_switch(1, True, 0, 3), reacquire_switch(0, False, 3, 3)
    ((0, 0), (1, 0))
    """
    if beta == 1:
        return (0, 0) if signal else (1, 0)
    lost = 0 if signal else lost + 1
    return (1, 0) if lost > reacquire_after else (0, lost)


@dataclass
class Supervisor:
    """Tracks beta_t and the handoff times over an episode.

    Args:
        reacquire_after: ``None`` for the paper's one-way switch; otherwise the number of
            consecutive contact-free ES steps tolerated before returning to RL (>= 0).

    Example:
        >>> s = Supervisor()
        >>> [s.update(t, c)[0] for t, c in enumerate([False, True, False, False])]
        [1, 0, 0, 0]
        >>> s.t_c, s.handoffs
        (1, [1])
        >>> r = Supervisor(reacquire_after=1)
        >>> [r.update(t, c)[0] for t, c in enumerate([True, False, False, False, True])]
        [0, 0, 1, 1, 0]
        >>> r.handoffs
        [0, 4]
    """

    reacquire_after: int | None = None
    beta: int = 1
    lost: int = 0
    handoffs: list[int] = field(default_factory=list)

    def __post_init__(self) -> None:
        ra = self.reacquire_after
        if ra is not None and (isinstance(ra, bool) or not isinstance(ra, int) or ra < 0):
            raise ValueError(f"reacquire_after must be None or an integer >= 0, got {ra!r}")

    @property
    def t_c(self) -> int | None:
        """The first handoff step (eq. beta_switch's t_c), None before any contact."""
        return self.handoffs[0] if self.handoffs else None

    def reset(self) -> None:
        self.beta, self.lost, self.handoffs = 1, 0, []

    def update(self, t: int, signal: bool) -> tuple[int, bool]:
        """``(beta_t, handoff)`` at step ``t`` given the contact signal observed at ``t``;
        ``handoff`` is True on a step where control passes from RL to ES."""
        prev = self.beta
        if self.reacquire_after is None:
            if self.t_c is None and signal:
                self.handoffs.append(t)
            self.beta = beta_switch(t, self.t_c)
        else:
            self.beta, self.lost = reacquire_switch(prev, signal, self.lost, self.reacquire_after)
            if prev == 1 and self.beta == 0:
                self.handoffs.append(t)
        return self.beta, prev == 1 and self.beta == 0
