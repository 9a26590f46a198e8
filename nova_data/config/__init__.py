"""Settings declared once (setting / section / CliForm), their checks and the TOML reader."""
