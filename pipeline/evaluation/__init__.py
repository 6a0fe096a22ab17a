"""Measuring the product: metrics and evaluation harnesses (instruments, not the product)."""
