"""``python -m facadex.cli`` = the ``facadex`` command."""

from facadex.cli.main import cli

if __name__ == "__main__":
    cli()
