"""Builders of Starbow's compositor node groups."""
