"""Seeing the result: meshcat scene (scene), result data (data), headless-browser
screenshots (browser), plots (plots) and the HTML/Markdown report (report).

Optional dependencies (meshcat, matplotlib) are imported here only, never by the core.
"""
