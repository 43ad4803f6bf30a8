"""Wire models (pydantic): units in the field names, unknown fields refused."""
