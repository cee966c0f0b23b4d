"""Stage 1, what is certified: symbolic maps checked as data (`symbolic`), the registered
systems' facts (`catalog`), the system x+ = f(x) with its safe set and box (`systems`,
Section III; with inputs or disturbances), the statement of what a certificate proves
(`statement`) and the schema of its file (`schema`)."""
