"""Evaluations: condition learning (`make eval`), out of distribution (`make eval-ood`), the VFE heads on
real footage, tokenizer coverage."""
