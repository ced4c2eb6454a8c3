"""The end-to-end demo: DriveSynth data, a base detector, two VLM-C4L rounds, a report — all over HTTP."""
