"""The physical twin of one module (a chain of length 1 plus its sensors) and its report."""
