"""Importers of other scene formats."""
