"""Studies on runs: figures of merit, comparisons, figures and the speed benchmark."""
