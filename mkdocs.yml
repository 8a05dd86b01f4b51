# The docs site: `python -m mkdocs build --strict` (tests/test_docs.py runs it in CI),
# `python -m mkdocs serve` to read it locally. Needs the `docs` extra (pyproject.toml).
site_name: vbc-trl
site_description: Learned image-based visual servoing with TorchRL (VBC-DSPG reproduction)
docs_dir: docs
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy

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
            docstring_style: google
            show_root_heading: true
            show_root_full_path: false
            show_source: false
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            heading_level: 2

# The per-run result sets are linked from the results pages, not listed in the nav.
not_in_nav: |
  /learners/**/results.md
  /results/**/results.md

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

nav:
  - Home: index.md
  - Use it:
      - Train: training.md
      - Browse runs: runs.md
      - Evaluate: evaluation.md
      - Result files: result_schema.md
      - Export a controller: export.md
      - Gymnasium and SB3: gymnasium.md
      - Ray: distributed.md
      - Foxglove: foxglove.md
  - Results:
      - The paper and the ladder: results.md
      - "The paper and the ladder: record": results_record.md
      - Learners: learners.md
      - "Learners: record": learners_record.md
      - Performance: performance.md
      - "Performance: record": performance_record.md
  - How it works:
      - Architecture: architecture.md
      - Geometry: geometry.md
      - Dynamics: dynamics.md
      - The rendered path: rendered_path.md
      - Reliability: reliability.md
      - Security: security.md
  - API reference:
      - reference/index.md
      - reference/sim.md
      - reference/control.md
      - reference/rl.md
      - reference/evaluation.md
      - reference/deploy.md
      - reference/gymnasium_env.md
