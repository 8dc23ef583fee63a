"""Integrators: how a batch of camera rays becomes colour."""

from .report import radiance as report_radiance

__all__ = ["report_radiance"]
