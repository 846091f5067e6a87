"""Jinja2 templates of the generated tree (file structure only; shipped as package data)."""
