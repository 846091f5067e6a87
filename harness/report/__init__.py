"""`apogen report`: the dissertation's tables and figures reproduced from the generated C."""
