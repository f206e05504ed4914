"""The networks: the RVQ tokenizer, the masked / residual transformers and the length estimator, the keypoint
net, the evaluator; their exact recovery from the shipped graphs and the torch reference sampling loop."""
