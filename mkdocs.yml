site_name: ppc_mj
site_description: A physics-backed testbed for distributed prescribed-performance formation attitude control of spacecraft
docs_dir: docs
site_dir: site
strict: true
exclude_docs: |
  figures/*.py
  gen_scenario_reference.py
  gen_recording_entities.py
  stale_figures.py
  runnable.py

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.details

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            filters: ["!^_"]
            show_signature_annotations: true
            separate_signature: true

validation:
  nav:
    omitted_files: warn
    not_found: warn
    absolute_links: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The headline result: headline.md
  - Scenarios:
      - Scenario files: scenarios.md
      - Scenario reference: scenario-reference.md
      - Faults: faults.md
      - Hardware: hardware.md
      - Navigation: navigation.md
  - Controllers:
      - Bring your own controller: controller.md
      - Python API: python-api.md
  - Studies:
      - Sweeps: sweeps.md
      - Falsification: falsification.md
      - Comparison with the baselines: comparison.md
      - Learned controllers (PettingZoo): learning.md
  - Outputs:
      - Command line and outputs: cli.md
      - Recordings and the viewer: recordings.md
      - Errors and exit codes: errors.md
  - Performance: performance.md
  - Design: design.md
  - Testing: testing.md
  - Writing these docs: contributing-docs.md
  - API reference:
      - ppc_mj (top level): reference/index.md
      - ppc_mj.api: reference/api.md
      - ppc_mj.controllers: reference/controllers.md
      - ppc_mj.maths: reference/maths.md
      - ppc_mj.agents: reference/agents.md
      - ppc_mj.scenario: reference/scenario.md
      - ppc_mj.loop: reference/loop.md
      - ppc_mj.metrics: reference/metrics.md
      - ppc_mj.outputs: reference/outputs.md
      - ppc_mj.studies: reference/studies.md
      - ppc_mj.envs: reference/envs.md
      - ppc_mj.errors: reference/errors.md
