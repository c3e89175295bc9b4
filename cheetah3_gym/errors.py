"""Errors shared by the command lines of every layer (``cheetah3_gym.app.cli`` and the
``add_parser`` modules of ``envs``, ``scores`` and ``training``), kept outside the layers so
that a sub-command never imports the application layer above it."""


class CommandError(ValueError):
    """Bad input on the command line: ``cheetah3_gym.app.cli.main`` prints the message as
    one line and exits with code 2."""
