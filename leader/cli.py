"""The ``leader`` command line: typer app with one subcommand per task.

Heavy imports happen inside the commands so that ``leader --help`` stays fast.
"""

from __future__ import annotations

import typer
from rich.console import Console

from leader.errors import LeaderError

app = typer.Typer(
    name="leader",
    help="LEADER LiDAR relocalization: synthetic data, training, evaluation.",
    no_args_is_help=True,
    add_completion=False,
    rich_markup_mode="rich",
)
console = Console(stderr=True)


@app.command()
def info() -> None:
    """Show versions, the torch device, and the presets that exist."""
    import torch

    from leader import __version__
    from leader.model.network import PRESETS

    console.print(f"leader {__version__}, torch {torch.__version__}, "
                  f"cuda available: {torch.cuda.is_available()}")
    console.print("model presets: " + ", ".join(sorted(PRESETS)))


def main() -> None:
    """Console entry point: run the app, turning library errors into one clear line."""
    try:
        app()
    except LeaderError as err:
        console.print(f"[bold red]error:[/] {err}")
        raise SystemExit(2) from err


if __name__ == "__main__":
    main()
