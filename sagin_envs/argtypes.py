"""argparse value types shared by the ``sagin-envs`` and ``sagin-fed`` commands."""

from __future__ import annotations

import argparse


def positive_int(text: str) -> int:
    """An integer >= 1, or an argparse error that says so."""
    return _int_at_least(text, 1)


def non_negative_int(text: str) -> int:
    """An integer >= 0 (seeds, indices), or an argparse error that says so."""
    return _int_at_least(text, 0)


def at_least_two(text: str) -> int:
    """An integer >= 2 (validation runs: a spread needs two), or an argparse error that says so."""
    return _int_at_least(text, 2)


def _int_at_least(text: str, minimum: int) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}, got {text!r}") from None
    if value < minimum:
        raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}, got {value}")
    return value
