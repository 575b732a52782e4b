module github.com/vln-eventkg/vln-eventkg/bench/loadgen

go 1.22
