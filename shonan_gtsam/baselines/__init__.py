"""Baselines the papers compare against, each returning a certified-the-same-way Result."""
