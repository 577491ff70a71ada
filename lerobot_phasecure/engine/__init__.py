"""The curation engine: dataset -> episodes -> phases -> segments -> metrics -> strategy -> kept -> dataset out."""
