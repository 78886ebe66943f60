"""Run directories and their files: create, resume, read; atomic writes and CSV I/O; the guards
(disk space, rendering, non-finite steps) checked before and during a run."""
