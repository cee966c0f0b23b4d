format: jb-book
root: index
parts:
  - caption: Theory
    chapters:
      - file: notebooks/01-safe-doa
      - file: notebooks/02-value-functions
      - file: notebooks/03-zubov-equation
      - file: notebooks/04-neural-solution
      - file: notebooks/05-verified-roas
  - caption: Examples
    chapters:
      - file: notebooks/06-van-der-pol
      - file: notebooks/07-two-machine
      - file: notebooks/08-power-4d
  - caption: Beyond the paper
    chapters:
      - file: notebooks/09-grown-region
      - file: notebooks/10-robust-doa
      - file: notebooks/11-controlled-case
      - file: notebooks/19-networks
  - caption: Verification
    chapters:
      - file: notebooks/12-verification-times
      - file: notebooks/13-authors-networks
  - caption: Results
    chapters:
      - file: notebooks/14-results
  - caption: User guide
    chapters:
      - file: notebooks/15-guide-your-system
      - file: notebooks/16-guide-certificates
      - file: notebooks/17-guide-scale
  - caption: Back matter
    chapters:
      - file: notebooks/18-methods
      - file: references
