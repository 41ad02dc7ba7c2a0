"""City models in and out: CityJSON/CityJSONSeq reading, façades from walls and the openings on
them, LOD3 writing, checks."""
