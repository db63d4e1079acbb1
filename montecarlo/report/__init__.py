"""The report: HTML (jinja2 templates in ``templates/``), its figures, and the PDF (WeasyPrint)."""
