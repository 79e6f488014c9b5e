"""How an MPC step's command was obtained (``MPCSolution.status``, ``Command.status``).

A ``StrEnum``: members compare equal to, hash like and format as their string values ('ok',
'fallback_shift', 'fallback_hover'), so counters, JSON summaries and older callers that compare
with the bare strings keep working.
"""

from __future__ import annotations

from enum import StrEnum


class MPCStatus(StrEnum):
    OK = "ok"  # the QP of this step was solved (or, on a cold start, iterated) and accepted
    FALLBACK_SHIFT = "fallback_shift"  # QP failed: the previous plan shifted by the elapsed time
    FALLBACK_HOVER = "fallback_hover"  # QP failed too often (or no plan yet): levelling hover
