"""Faults on real files, processes and clients, across the packages."""
