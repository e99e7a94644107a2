"""The patient: CT volumes, the synthetic vertebra, the bone surface, registration, the plan and
its check, the task geometry.
"""
