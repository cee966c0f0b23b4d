"""Stage 8, the external verifiers: conditions written for alpha-beta-CROWN, dReal and SMT2
(`export`), dReal's Python interface (`dreal_backend`) and the tools' command lines
(`external`)."""
