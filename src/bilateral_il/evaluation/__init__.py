"""evaluation: rig demos and acceptance checks, judging runs, experiments and reports."""
