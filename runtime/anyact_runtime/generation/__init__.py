"""Generation: the text encoder, masked sampling with guidance, windows for long motions, the cue-fit
refinement and the product `generate()` over the ONNX graphs."""
