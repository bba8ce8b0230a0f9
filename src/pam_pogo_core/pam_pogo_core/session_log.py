"""The session metadata a session bag carries in its ``custom_data`` (docs/ARCHITECTURE.md,
"Bags"): the session events, the conditions they delimit, and the mode changes.

One definition for the recorder node (which sees the events and modes as messages) and the
in-process runner (which makes them), so both write the same metadata and every analysis reads
either. Values are stored as JSON (sorted keys), as ``BagWriter.update_custom_data`` takes them.
"""
from __future__ import annotations

import json
from typing import Any, Sequence


def metadata_values(**entries: Any) -> dict[str, str]:
    """``custom_data`` values: strings as they are, everything else as sorted-key JSON."""
    return {k: v if isinstance(v, str) else json.dumps(v, sort_keys=True)
            for k, v in entries.items()}


class SessionLog:
    """Session events, conditions and mode changes, as they go into a bag's custom_data."""

    def __init__(self) -> None:
        self.events: list[dict[str, Any]] = []
        self.conditions: list[dict[str, Any]] = []
        self.mode_changes: list[dict[str, Any]] = []
        self.condition = ''
        self._last_mode: tuple | None = None

    def event(self, stamp_ns: int, now_ns: int, kind: str, label: str,
              detail: str) -> dict[str, str]:
        """A session event (its header stamp, or the log time when unstamped); returns the
        custom_data entries it changes."""
        entry = {'t_ns': stamp_ns or now_ns, 'kind': kind, 'label': label, 'detail': detail}
        self.events.append(entry)
        if kind == 'condition_start':
            self.conditions.append({'label': label, 'start_ns': entry['t_ns'], 'end_ns': None})
        elif kind == 'condition_end':
            for c in reversed(self.conditions):
                if c['label'] == label and c['end_ns'] is None:
                    c['end_ns'] = entry['t_ns']
                    break
        values = metadata_values(events=self.events, conditions=self.conditions,
                                 condition=label if kind == 'condition_start' else self.condition)
        if kind == 'condition_start':
            self.condition = label
        return values

    def mode(self, stamp_ns: int, now_ns: int, *, mode: str, sync: bool, estimator: str,
             pogo: bool, amplitude_scale: Sequence[float], offset: Sequence[float],
             message: str) -> dict[str, str]:
        """A /pam/mode sample; returns the custom_data entries it changes (none for a repeat
        of the same mode settings)."""
        key = (mode, sync, estimator, pogo, tuple(amplitude_scale), tuple(offset))
        if key == self._last_mode:
            return {}
        self._last_mode = key
        self.mode_changes.append({
            't_ns': stamp_ns or now_ns, 'mode': mode, 'sync': sync, 'estimator': estimator,
            'pogo': pogo, 'amplitude_scale': [float(v) for v in amplitude_scale],
            'offset': [float(v) for v in offset], 'message': message})
        return metadata_values(mode_changes=self.mode_changes)
