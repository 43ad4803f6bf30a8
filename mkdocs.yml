# The docs site: `.venv/bin/mkdocs serve` to read it while writing, `.venv/bin/mkdocs build --strict` to build it
# into site/ (tests/test_docs.py builds it in the suite, and runs every shell and Python block of docs/).
site_name: gantry-lab
site_description: The Quanser IP02 cart-and-pendulum lab in a browser, against the real rig or its digital twin
repo_name: gantry-lab
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  font: false  # the system's fonts: the site, like the page, fetches nothing from elsewhere
  features: [navigation.sections, navigation.top, toc.follow, content.code.copy]
  palette:
    primary: blue grey
nav:
  - Home: index.md
  - The student's guide: student.md
  - The instructor's guide: instructor.md
  - The lab manager's guide: lab-manager.md
  - Deployment: deployment.md
  - Configuration: configuration.md
  - The REST and websocket API: api.md
  - The maintainer's guide: maintainer.md
  - gantry_core (the Python library):
      - Overview: library.md
      - Reference: reference.md
hooks:
  - scripts/docs_hooks.py
markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            members_order: source
            heading_level: 2
validation:
  links:
    absolute_links: warn
    unrecognized_links: warn
    anchors: warn
