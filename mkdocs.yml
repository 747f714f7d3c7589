site_name: haptic-cosim
site_description: FMI 2.0 co-simulation units and master for a steer-by-wire haptic interface and a passive resistance therapy robot
docs_dir: docs
# `mkdocs build --strict` (what .ci/run does) writes here; ignored by git
site_dir: site
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
hooks:
  - docs/hooks/cli_reference.py   # commands/*.md: reference rendered from cosim/cli.py's parsers
exclude_docs: |
  hooks/
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    absolute_links: warn
    unrecognized_links: warn
    anchors: warn
# New pages: add a line under the section they belong to (a page not in nav is a warning,
# so --strict fails on it).
nav:
  - Home: index.md
  - Getting started: getting_started.md
  - Commands:
      - Overview: commands/index.md
      - cosim build: commands/build.md
      - cosim run: commands/run.md
      - cosim inspect: commands/inspect.md
      - cosim plot: commands/plot.md
      - cosim report: commands/report.md
      - cosim plan: commands/plan.md
      - cosim validate: commands/validate.md
      - cosim sweep: commands/sweep.md
      - cosim identify: commands/identify.md
  - Systems:
      - Steer-by-wire: systems/sbw.md
      - Steer-by-wire on the rig: sbw_rig.md
      - Therapy robot: systems/rehab.md
      - Safe therapy robot: rehab_safe.md
      - "Spec: steer-by-wire": spec/sbw.md
      - "Spec: therapy robot": spec/rehab.md
  - Engine:
      - Master algorithms and SSP support: master.md
      - Building FMUs, and hosts: building.md
      - Using our FMUs in other tools: other_tools.md
      - Parameter sets: parameter_sets.md
      - Enumerations: enumerations.md
      - Reliability limits: reliability.md
      - Performance: performance.md
  - Workflows:
      - HIL bring-up: hil.md
      - Scenarios and the live console: console.md
      - Validation: validation.md
      - Identification from rig logs: identification.md
      - Sweeps: sweeps.md
  - Design notes:
      - Overview: design/index.md
      - SBW MRAC gains and robust update: design/sbw_gains.md
      - SBW sweep studies: design/sbw_studies.md
      - SBW rig controller settings: design/sbw_rig_controller.md
      - Rig-grade MRAC: design/rig_mrac.md
  - Development:
      - Conventions, tests, benchmarks: development.md
      - Runnable doc examples: doc_examples.md
