"""The verification harness: everything downstream of the generated C (it never edits it)."""
