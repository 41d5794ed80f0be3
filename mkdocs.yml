site_name: eplab
site_description: A numerical laboratory for Hamiltonian systems near resonance
docs_dir: docs
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - tables
  - toc:
      permalink: true
  - admonition
  - pymdownx.superfences
hooks:
  - docs/hooks.py
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          options:
            docstring_style: google
            show_source: false
            show_signature_annotations: true
validation:
  links:
    not_found: warn
    anchors: warn
    unrecognized_links: warn
exclude_docs: |
  *.py
  notebooks/
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Studies:
      - The paper's studies: paper-studies.md
      - The resonance domain: deps-fit.md
      - The law on the whole family: family-law.md
      - Full against truncated: full-vs-truncated.md
      - Continuation: continuation.md
      - Chaos maps: chaos-maps.md
      - Work against precision: work-precision.md
  - Using eplab:
      - Your own Hamiltonian: your-own-hamiltonian.md
      - Recordings, figures and reviews: reviews.md
      - Sweeps and clusters: clusters.md
      - Guarantees: guarantees.md
  - Inside:
      - The model: model.md
      - The method catalogue: methods.md
      - The compiled core: compiled-core.md
      - Performance: performance.md
      - The layout of the code: layout.md
      - The Python API: api.md
