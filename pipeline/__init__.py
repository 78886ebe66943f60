"""mindagger `pipeline` package."""
