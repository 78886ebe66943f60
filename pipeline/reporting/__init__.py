"""Reporting, outside the training loops: metrics files and figures, charts, evaluation videos,
loggers and the progress bar."""
