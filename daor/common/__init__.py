"""What every layer of daor shares, below all of them: its errors, atomic writes, checks of
values, one writer per folder, output paths checked before work, dataclass options and the
project's vocabulary. Nothing here imports another daor package."""
