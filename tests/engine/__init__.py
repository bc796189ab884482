"""Pure engine tests (app/engine and the CLI commands over it): numbers against independent computations."""
