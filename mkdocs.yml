# The guide: `mkdocs build` writes it into site/ (git-ignored), which the API serves at /guide/.
# The test suite builds it with --strict (tests/test_docs_site.py): a broken link, a missing page or
# a docstring mkdocstrings cannot read fails. Nothing is fetched from the network, at build or read time.
site_name: shadowgt
site_description: Ground-truth data sets of shadows cast by static objects outdoors
docs_dir: docs
site_dir: site
# Directory URLs (lab/ → lab/index.html): the lab form links to /guide/lab/#<anchor>.
use_directory_urls: true
strict: true

theme:
  name: material
  font: false            # no Google Fonts: the lab may have no internet
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

extra_css:
  - css/extra.css

hooks:
  - scripts/mkdocs_hooks.py

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: numpy
            # numpydoc's reStructuredText habits (roles, ``literals``, [1]_) read as Markdown:
            extensions: ["scripts/griffe_rst.py:RstDocstrings"]
            show_root_heading: true
            show_root_full_path: true
            show_source: false
            show_signature_annotations: true
            separate_signature: false
            members_order: source
            show_if_no_docstring: false
            filters: ["!^_"]
            heading_level: 2

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight:
      use_pygments: true
  - pymdownx.details

validation:
  links:
    anchors: warn        # a link to a heading that is not there fails the strict build
    unrecognized_links: warn

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Guides:
      - The lab form: lab.md
      - Footage as the input: footage-input.md
      - Real footage: footage.md
      - Fitting the scene to footage: fit.md
      - Scenes: scenes.md
      - Cameras: cameras.md
      - What a job writes: outputs.md
      - Running a service: operations.md
      - Containers: containers.md
  - Reference:
      - Conventions: conventions.md
      - The job request: request.md
      - HTTP API: http-api.md
      - Python API:
          - reference/index.md
          - shadowgt: reference/shadowgt.md
          - shadowgt.sun: reference/sun.md
          - shadowgt.plan: reference/plan.md
          - shadowgt.camera: reference/camera.md
          - shadowgt.distortion: reference/distortion.md
          - shadowgt.evaluation: reference/evaluation.md
          - shadowgt.fit: reference/fit.md
          - shadowgt.calibrate: reference/calibrate.md
          - shadowgt.pose: reference/pose.md
          - shadowgt.mask: reference/mask.md
          - shadowgt.truth: reference/truth.md
          - shadowgt.passes: reference/passes.md
          - shadowgt.request: reference/request.md
          - shadowgt.footage: reference/footage.md
          - shadowgt.errors: reference/errors.md
          - shadowgt.settings: reference/settings.md
  - Design:
      - The shape of the code: design.md
      - Kinds of truth: design-truth.md
  - Benchmarks: BENCHMARKS.md
  - Reliability: RELIABILITY.md
