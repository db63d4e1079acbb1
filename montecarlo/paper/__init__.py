"""The seed paper (Csobán 2022): its printed tables as data and their reproduction."""
