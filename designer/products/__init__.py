"""What a design hands to its user: the text report, plots, the generated controller
module and the LaTeX proof sketch.  Only this layer (and the CLI and the widget) writes
files or draws."""
