# Jupyter Book configuration. Notebooks are executed beforehand by tools/run_notebooks.py
# (papermill, with a profile), so the book renders them as they are.
title: "safedoa: safe domains of attraction, learned and verified"
author: safedoa developers
copyright: "2026"
only_build_toc_files: true
# notebooks being executed are staged as hidden .NAME.tmp.ipynb files beside the pages
exclude_patterns: [_build, "**.ipynb_checkpoints", "**/.*.ipynb"]

execute:
  execute_notebooks: "off"

bibtex_bibfiles:
  - references.bib

sphinx:
  extra_extensions:
    - sphinx-mathjax-offline
  config:
    html_show_copyright: false
    html_static_path: ["_static"]
    html_css_files: ["wrap.css"]
    # the certificates and figures the example chapters write (report.downloads), beside the pages
    html_extra_path: ["downloads"]
    mathjax3_config:
      tex:
        macros:
          R: "\\mathbb{R}"

html:
  use_repository_button: false
  use_issues_button: false
  home_page_in_navbar: true

parse:
  myst_enable_extensions:
    - dollarmath
    - amsmath

latex:
  latex_documents:
    targetname: safedoa.tex
