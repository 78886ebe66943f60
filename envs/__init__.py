"""mindagger `envs` package."""
