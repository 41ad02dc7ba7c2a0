"""City models in and out: CityJSON/CityJSONSeq reading, façades from walls, LOD3 writing, checks."""
