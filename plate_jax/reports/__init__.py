"""How results are shown: markdown tables (tables.py) and figures (figures.py, with matplotlib)."""


def checkpoint_suffix(checkpoint: str | int) -> str:
    """What names one checkpoint's outputs (results{suffix}.json, figures/plans{suffix}.png): nothing for 'best',
    '_latest', or '_step16' for step 16, so evaluating another checkpoint never overwrites best's results."""
    if checkpoint == "best":
        return ""
    return f"_{checkpoint}" if isinstance(checkpoint, str) else f"_step{checkpoint}"
