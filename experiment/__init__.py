"""clutterkit.experiment: the source works' headline experiments, one command each."""
