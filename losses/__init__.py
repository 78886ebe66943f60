"""mindagger `losses` package."""
