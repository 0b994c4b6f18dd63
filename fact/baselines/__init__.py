"""What a mapping engineer has without FACT, measured on the same pairs: CorAl, registration residuals and
whole-cloud distances (one module each)."""
