"""`safedoa check`: an independent re-validation of a certificate, as a list of obligations.

The claim is derived from the certificate's statement (the system, as data: no file the
certificate names is imported) and discharged obligation by obligation
(`obligations.OBLIGATIONS`): relations between the recorded numbers, and evidence re-proved
with a separately written arithmetic. Nothing here imports the engine that made the
certificate; each module has its twin there, written again:

| module          | what it holds                                               | the engine's twin |
|-----------------|-------------------------------------------------------------|-------------------|
| `intervals`     | the interval kernel, outward-rounded over numpy             | `safedoa.enclosures.bounds` |
| `affine`        | affine (first-order) arithmetic with a rounding remainder   | `safedoa.enclosures.affine` |
| `taylor2`       | second-order arithmetic on [-1, 1]^n                        | `safedoa.enclosures.taylor2` |
| `functions`     | the bounded functions of the conditions (V_P, g, f, L, W_N) | `safedoa.enclosures.bounds`, `safedoa.enclosures.netbounds` |
| `leaves`        | the conditions, the partition of X, the re-proof of leaves  | `safedoa.search.verify` |
| `reach`         | own enclosures of f^j (Lohner's QR frame)                   | `safedoa.enclosures.reach` |
| `cells`         | the grown cells, re-proved round by round                   | `safedoa.certificates.grow` |
| `quadratic`     | the closed form of c1 and the extents of {V_P <= c}         | `safedoa.certificates.quadratic` |
| `reader`        | the files read within limits, the claim typed               | `safedoa.certificates.certfile` (writing) |
| `obligations`   | the obligations, and the relations between the numbers      | `safedoa.certificates.certificate` |
| `verdict`       | the obligations discharged in order, the answer             | `safedoa.certificates.pipeline` |

The book's chapter 16 tabulates the obligations (`OBLIGATIONS`).
"""
from .cells import CELL_ARRAYS, cell_arrays, check_cells
from .functions import Checker
from .intervals import I
from .leaves import conditions, partition_error, prove
from .obligations import OBLIGATIONS, Obligation, relations
from .reach import Reach, Taylor
from .reader import (
                     FORMAT,
                     Certificate,
                     CertificateError,
                     Claim,
                     GrowthClaim,
                     NotACertificate,
                     printable,
                     read_certificate,
                     read_json,
                     sha256,
)
from .verdict import check_certificate, kept_check

__all__ = ["CELL_ARRAYS", "OBLIGATIONS", "FORMAT", "Certificate", "CertificateError", "Checker", "Claim", "GrowthClaim",
           "I", "NotACertificate", "cell_arrays",
           "Obligation", "Reach", "Taylor", "check_cells", "check_certificate", "conditions", "kept_check",
           "partition_error", "printable", "prove", "read_certificate", "read_json", "relations", "sha256"]
