"""Figures and the HTML report of an experiment directory (`daor report`)."""

from daor.report.html_page import write_report

__all__ = ["write_report"]
