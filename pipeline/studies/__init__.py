"""Studies over trained runs: ``make compare`` (variants x seeds), the target report, the
buzz-wire robustness tables."""
