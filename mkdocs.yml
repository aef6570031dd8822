# bco's documentation site: `tools/docs.sh` builds it into site/ (mkdocs build --strict).
site_name: bco
site_description: "Imitation learning from observation: BCO*, its baselines, a Rust core with a Python package."
docs_dir: docs
site_dir: site
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

# The run records kept beside the comparison figures are data, not pages.
exclude_docs: |
  results/comparison/runs/

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.inlinehilite
  # Tutorials include their code from the scripts CI runs (docs/tutorials/*.py, *.sh), and the
  # concept pages bco's own source: a missing file or section fails the build.
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

hooks:
  # The CLI reference, generated from clap at build time; tutorials hold only included code.
  - tools/mkdocs_hooks.py

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          # Read statically (griffe): the package's modules and its stub, no build needed.
          paths: [crates/bco-py/python]
          options:
            docstring_style: sphinx
            show_root_heading: true
            show_root_full_path: true
            show_source: false
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]
            merge_init_into_class: true

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Tutorials:
      - BCO* on your own Gymnasium env: tutorials/own-env.md
      - BCO* from your own logs: tutorials/own-logs.md
      - Reproducing the paper's figures: tutorials/paper-figures.md
      - Sweeps on Slurm: tutorials/slurm.md
      - Watching runs in TensorBoard: tutorials/tensorboard.md
  - Concepts:
      - Algorithm 1 in bco_star.rs: concepts/algorithm-1.md
      - Run directories and resume: concepts/run-directories.md
      - Datasets and Minari: concepts/datasets.md
      - Environments and exactness: concepts/environments.md
  - Guides:
      - From Python: guide/python.md
      - The bco command: guide/cli.md
      - Experts: guide/experts.md
      - Sweeps: guide/sweeps.md
  - Results:
      - Overview: results/index.md
      - MountainCar-v0: results/mountaincar/README.md
      - HalfCheetah-v5: results/halfcheetah/README.md
      - Ant-v5: results/ant/README.md
      - Ant-v5, noiseless expert: results/ant-noiseless/README.md
      - Every learner compared: results/comparison/README.md
      - Beyond the paper, semi-supervised: results/semi-supervised/README.md
  - Benchmarks: benchmarks.md
  - Reference:
      - Python API: reference/python.md
      - CLI: reference/cli.md
  - Development: development.md
