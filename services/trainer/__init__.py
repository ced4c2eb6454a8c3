"""The trainer service: the job submission API and the `train` queue's worker (replay fine-tuning)."""
