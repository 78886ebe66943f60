"""mindagger `collectors` package."""
