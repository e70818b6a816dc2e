"""``python -m leader ...`` runs the CLI; ``torchrun --nproc-per-node N -m leader train ...``
starts N training processes."""

from leader.cli import main

main()
