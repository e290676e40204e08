project = "slodpy"
extensions = ["myst_parser", "numpydoc", "sphinx.ext.autosummary", "sphinx.ext.autodoc"]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build"]
numpydoc_show_class_members = False
autosummary_generate = True
templates_path = ["_templates"]
myst_heading_anchors = 3
