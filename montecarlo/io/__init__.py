"""Files in and out: study files (TOML), case tables (CSV) and the drive keys they share,
numbers as text, atomic writes, Parquet.
"""
