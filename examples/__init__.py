"""Data only: the shipped example inputs, installed as the package data ``anyact_runtime.examples``
(``pyproject.toml`` maps this folder there; ``anyact_runtime.resources`` reads it)."""
