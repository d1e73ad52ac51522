"""msk's files: the Parquet writer, session/1, run/1, control.toml and gains.toml."""
