"""Training runs: the trainer, its loss, schedule, weight average, validation, model selection, run log and
torch.distributed support."""
