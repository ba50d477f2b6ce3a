"""Reading session logs, fitting CSF, masking and psychometric slope, plots and validation statistics."""
