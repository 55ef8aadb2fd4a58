"""Placeholder: `snapopt bench` (issue 5) is being written."""


def add_arguments(p):
    p.add_argument("--quick", action="store_true")


def run(args) -> int:
    from .errors import InputError
    raise InputError("bench: not implemented yet")
