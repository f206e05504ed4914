"""Training stages: the tokenizer, the base generator, the adapters (stage 1 and 2) and the keypoint heads."""
