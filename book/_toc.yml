format: jb-book
root: index
parts:
  - caption: Theory
    chapters:
      - file: notebooks/02-value-functions
