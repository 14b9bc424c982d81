"""Placeholder while this command group is being written; registers no commands yet."""

import argparse


def register(commands: argparse._SubParsersAction) -> None:
    """Add this group's commands to `daor data`."""
