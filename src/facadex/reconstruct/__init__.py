"""From panoramas and façades to openings: view selection, rectification, openings from masks,
regularisation, fusion."""
