import os

# the gallery's scripts run during the build: no progress bars, no windows
os.environ.setdefault("SLODPY_NO_PROGRESS", "1")
os.environ.setdefault("MPLBACKEND", "Agg")

project = "slodpy"
extensions = ["myst_parser", "numpydoc", "sphinx.ext.autosummary", "sphinx.ext.autodoc",
              "sphinx_gallery.gen_gallery"]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build"]
numpydoc_show_class_members = False
autosummary_generate = True
templates_path = ["_templates"]
myst_heading_anchors = 3

# the gallery: every examples/plot_*.py is run and its figures and code embedded
sphinx_gallery_conf = {
    "examples_dirs": "../examples",
    "gallery_dirs": "auto_examples",
    "filename_pattern": r"/plot_",
    "abort_on_example_error": True,
    "download_all_examples": False,
    "within_subsection_order": "FileNameSortKey",
    "show_memory": False,
}
