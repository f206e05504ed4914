"""Data only: the shipped models, installed as the package data ``anyact_runtime.models``
(``pyproject.toml`` maps this folder there; ``anyact_runtime.resources`` reads it)."""
