# The documentation site: `make docs` builds it into build/site/ (pip install -e '.[docs]').
# Every ```python block of these pages runs in the test suite (tests/test_docs.py), and every
# `esdrl ...` line of a ```bash block is parsed by the real parser there.
site_name: esdrl
site_description: Deep RL with bounded extremum seeking for robust robot manipulation
docs_dir: docs/site
site_dir: build/site
strict: true
theme:
  name: material
  features: [navigation.sections, content.code.copy]
markdown_extensions:
  - admonition
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
plugins:
  - search
  # Link titles only on links out of the site: an API entry's title is its signature or
  # its value, which as a tooltip over every cross-reference says nothing the link does not.
  - autorefs:
      link_titles: external
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            extensions:
              - docs/griffe_docstrings.py:ReSTDocstrings
            docstring_style: google
            show_source: false
            members_order: source
            show_root_heading: true
            show_if_no_docstring: false
            filters: ["!^_"]
            heading_level: 2
nav:
  - Home: index.md
  - Tour: tour.md
  - How-to:
      - Your own policy: howto/policy.md
      - A new shift family: howto/shift-family.md
      - A new controller: howto/controller.md
      - Adapting to the plant: howto/adapt.md
      - Plugins and Gymnasium ids: howto/plugins.md
      - The atlas on a Ray cluster: howto/ray.md
      - Reading the report: howto/report.md
  - Training: training.md
  - Experiments: experiments.md
  - Results: results.md
  - Guarantees: guarantees.md
  - API:
      - esdrl: api/esdrl.md
      - esdrl.storage: api/storage.md
      - esdrl.envs: api/envs.md
      - esdrl.control: api/control.md
      - esdrl.rl: api/rl.md
      - esdrl.experiments: api/experiments.md
      - esdrl.experiments.reproduce: api/reproduce.md
      - esdrl.experiments.atlas: api/atlas.md
      - esdrl.experiments.sweep: api/sweep.md
      - esdrl.cli: api/cli.md
