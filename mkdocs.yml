site_name: tcmdp
site_description: Time-constrained robust MDPs, exact theory and deep TC agents
docs_dir: docs
site_dir: site
strict: true
hooks:
  - docs/api_source.py
exclude_docs: |
  *.py
theme:
  name: material
nav:
  - Home: index.md
  - Design notes: design.md
  - How do I ...:
      - Exact TC value of my MDP: howto/exact-tc-value.md
      - Compare formulations: howto/compare-formulations.md
      - Train a TC agent: howto/train-tc-agent.md
      - My own policy through the protocols: howto/own-policy.md
      - Run a sweep on a cluster: howto/run-sweep.md
  - Theory: theory.md
  - Ensembles: ensembles.md
  - Environments: environments.md
  - Training: training.md
  - Evaluation: evaluation.md
  - Protocol: protocol.md
  - Report: report.md
  - Sweeps: sweep.md
  - Studies: studies.md
  - Notebooks: notebooks.md
  - Installing: install.md
  - Reproducibility: reproducibility.md
  - Ecosystem: ecosystem.md
  - Reliability: reliability.md
  - Benchmarks: benchmarks.md
  - Learning tests over seeds: learning_seeds.md
  - Is the TC worst case a worst case: worst_case_check.md
  - The TC worst case at the study's radius: tc_natures.md
  - What the simulating natures cost: natures_cost.md
  - An exact yardstick at the study's radius: exact_yardstick.md
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [build/api-src]
          options:
            docstring_style: numpy
            show_submodules: false
            show_if_no_docstring: true
            heading_level: 1
            show_root_heading: true
            show_source: false
            members_order: source
            filters: ["!^_"]
            show_signature_annotations: true
            separate_signature: true
markdown_extensions:
  - toc:
      permalink: true
  - tables
  - admonition
