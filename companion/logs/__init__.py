"""Run logs (`runlog`: run.csv, summary.json, the one `Transition` record of the mode machine)
and their figures (`plots`, matplotlib imported lazily). No printing."""
