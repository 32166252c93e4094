"""Errors that a user can fix: the CLI turns them into one line on stderr and exit code 2."""

from __future__ import annotations


class InputError(ValueError):
    """Bad input or usage: a missing file, an unreadable video, a wrong YAML key, ...

    The message is one line that names the problem and says how to fix it, e.g.
    ``"positive video 'cow.mp4' not found: check the path (relative to tasks/cow_top.yaml)"``.
    """
