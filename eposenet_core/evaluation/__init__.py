"""Running a model over a dataset: inference, metrics, baselines, reports and the retrieval database."""
