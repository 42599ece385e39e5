"""Commands users run: simulate, train, evaluate, compare, reproduce, mass (thin over the library)."""
