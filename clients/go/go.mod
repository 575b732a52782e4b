module github.com/vln-eventkg/vln-eventkg/clients/go

go 1.22
