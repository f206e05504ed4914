"""AnyAct training (needs the `[train]` extra: torch)."""
