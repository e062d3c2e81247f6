"""bbverify: runtime assurance with the Black-Box Simplex Architecture."""

from bbverify.errors import (
    BBVerifyError,
    DimensionMismatch,
    InvalidArgument,
    MalformedCertificate,
    UnsupportedOperation,
)

__all__ = [
    "BBVerifyError",
    "DimensionMismatch",
    "InvalidArgument",
    "MalformedCertificate",
    "UnsupportedOperation",
]
__version__ = "0.1.0"
