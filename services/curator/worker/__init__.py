"""The `curate` worker's jobs: encode and score batches, re-score the stored pool."""
