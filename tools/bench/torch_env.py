"""What the torch scripts (tools/bench, tools/fixtures) report about the BLAS torch runs on."""


def blas_libraries():
    """The BLAS libraries mapped into this process once torch is imported (Debian's python3-torch links the
    libblas.so.3 alternative: the reference BLAS of libblas3 unless libopenblas0-pthread is installed,
    about 10x slower on the networks' layers)."""
    try:
        with open("/proc/self/maps") as f:
            return ", ".join(sorted({line.split()[-1] for line in f if "blas" in line.lower()})) or "unknown"
    except OSError:
        return "unknown"


def is_reference_blas(libs):
    return "openblas" not in libs.lower() and "mkl" not in libs.lower()
